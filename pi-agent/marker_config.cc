// JSON codec and validation of the segmenter's marker colour configuration.
#include "pi-agent/marker_config.h"

#include <set>

#include "core/json_doc.h"

namespace station::agent {
namespace {

using core::FieldReader;
using core::Json;

// Reads a two-element integer range [lo, hi] within [0, limit]; `ordered`:
// lo <= hi (S and V; a hue range may wrap).
void ReadRange(const FieldReader& r, const Json& obj, const std::string& ptr,
               const std::string& key, int limit, bool ordered, int* lo, int* hi) {
  if (!r.Has(obj, key)) return;
  const Json& a = r.Array(obj, ptr, key);
  if (a.size() != 2 || !a[0].is_number_integer() || !a[1].is_number_integer()) {
    r.Fail(ptr + "/" + key, "expected two integers [min, max]");
  }
  const int64_t a0 = a[0].get<int64_t>(), a1 = a[1].get<int64_t>();
  if (a0 < 0 || a0 > limit || a1 < 0 || a1 > limit) {
    r.Fail(ptr + "/" + key, "values must be 0.." + std::to_string(limit));
  }
  // Here rather than in Validate, so the error names the marker as given.
  if (ordered && a0 > a1) r.Fail(ptr + "/" + key, "need min <= max");
  *lo = static_cast<int>(a0);
  *hi = static_cast<int>(a1);
}

MarkerSpec ReadMarker(const FieldReader& r, const Json& m, const std::string& ptr,
                      const MarkerConfig& base) {
  if (!m.is_object()) r.Fail(ptr, "expected an object");
  const int64_t id = r.Integer(m, ptr, "id");
  if (id < 1 || id > 255) r.Fail(ptr + "/id", "must be 1..255");
  MarkerSpec spec;
  if (const MarkerSpec* old = base.Find(static_cast<int>(id))) spec = *old;
  spec.id = static_cast<int>(id);
  if (r.Has(m, "name")) spec.name = r.String(m, ptr, "name");
  if (spec.name.empty()) spec.name = "marker" + std::to_string(id);
  ReadRange(r, m, ptr, "h", 179, false, &spec.h_min, &spec.h_max);
  ReadRange(r, m, ptr, "s", 255, true, &spec.s_min, &spec.s_max);
  ReadRange(r, m, ptr, "v", 255, true, &spec.v_min, &spec.v_max);
  spec.min_area_px = r.NumberOr(m, ptr, "min_area", spec.min_area_px);
  spec.max_area_px = r.NumberOr(m, ptr, "max_area", spec.max_area_px);
  spec.min_circularity = r.NumberOr(m, ptr, "min_circularity", spec.min_circularity);
  spec.min_aspect = r.NumberOr(m, ptr, "min_aspect", spec.min_aspect);
  spec.max_edge_error_px = r.NumberOr(m, ptr, "max_edge_error", spec.max_edge_error_px);
  spec.min_quality = r.NumberOr(m, ptr, "min_quality", spec.min_quality);
  return spec;
}

}  // namespace

core::Status MarkerConfig::Validate() const {
  if (markers.empty()) return core::Fail("markers: at least one marker is needed");
  if (markers.size() > 254) return core::Fail("markers: at most 254 markers");
  std::set<int> ids;
  for (size_t i = 0; i < markers.size(); ++i) {
    const MarkerSpec& m = markers[i];
    const std::string at = "markers[" + std::to_string(i) + "]";
    if (m.id < 1 || m.id > 255) return core::Fail(at + ".id: must be 1..255");
    if (!ids.insert(m.id).second)
      return core::Fail(at + ".id: duplicate marker id " + std::to_string(m.id));
    if (m.h_min < 0 || m.h_min > 179 || m.h_max < 0 || m.h_max > 179)
      return core::Fail(at + ".h: must be 0..179");
    if (m.s_min > m.s_max || m.s_min < 0 || m.s_max > 255)
      return core::Fail(at + ".s: need 0 <= min <= max <= 255");
    if (m.v_min > m.v_max || m.v_min < 0 || m.v_max > 255)
      return core::Fail(at + ".v: need 0 <= min <= max <= 255");
    if (!(m.min_area_px >= 1.0)) return core::Fail(at + ".min_area: must be >= 1");
    if (!(m.max_area_px >= m.min_area_px)) return core::Fail(at + ".max_area: must be >= min_area");
    if (!(m.min_circularity >= 0.0 && m.min_circularity <= 1.0))
      return core::Fail(at + ".min_circularity: must be 0..1");
    if (!(m.min_aspect >= 0.0 && m.min_aspect <= 1.0))
      return core::Fail(at + ".min_aspect: must be 0..1");
    if (!(m.max_edge_error_px > 0.0)) return core::Fail(at + ".max_edge_error: must be > 0");
    if (!(m.min_quality >= 0.0 && m.min_quality <= 1.0))
      return core::Fail(at + ".min_quality: must be 0..1");
  }
  if (max_per_id < 1 || max_per_id > 64) return core::Fail("max_per_id: must be 1..64");
  return core::OkStatus();
}

const MarkerSpec* MarkerConfig::Find(int id) const {
  for (const auto& m : markers) {
    if (m.id == id) return &m;
  }
  return nullptr;
}

MarkerConfig DefaultMarkerConfig() {
  // Hue centres: green 60, yellow 30, blue 120, red 0 (OpenCV units). Value
  // from 50 keeps the dark background out; saturation from 90 keeps grey,
  // white highlights and skin-coloured clutter out.
  MarkerConfig c;
  c.markers = {
      {1, "green", 45, 80, 90, 255, 50, 255},
      {2, "yellow", 20, 38, 90, 255, 50, 255},
      {3, "blue", 100, 130, 90, 255, 50, 255},
      {4, "red", 170, 8, 90, 255, 50, 255},
  };
  return c;
}

core::Result<MarkerConfig> ParseMarkerConfig(std::string_view text, const std::string& source,
                                             const MarkerConfig& base) {
  auto doc = core::ParseJsonDoc(text, source);
  if (!doc.ok()) return doc.error();
  auto config = core::DecodeJson<MarkerConfig>(*doc, [&](const FieldReader& r) {
    const Json& root = r.Root();
    if (!root.is_object()) r.Fail("", "expected a JSON object");
    MarkerConfig out = base;
    if (r.Has(root, "max_per_id")) {
      const int64_t n = r.Integer(root, "", "max_per_id");
      if (n < 1 || n > 64) r.Fail("/max_per_id", "must be 1..64");
      out.max_per_id = static_cast<int>(n);
      if (!r.Has(root, "markers")) return out;
    }
    const Json& markers = r.Array(root, "", "markers");
    std::set<int> seen;
    for (size_t i = 0; i < markers.size(); ++i) {
      const std::string ptr = "/markers/" + std::to_string(i);
      MarkerSpec spec = ReadMarker(r, markers[i], ptr, base);
      if (!seen.insert(spec.id).second)
        r.Fail(ptr + "/id", "duplicate marker id " + std::to_string(spec.id));
      bool replaced = false;
      for (auto& m : out.markers) {
        if (m.id == spec.id) {
          m = spec;
          replaced = true;
        }
      }
      if (!replaced) out.markers.push_back(spec);
    }
    return out;
  });
  if (!config.ok()) return config.error();
  if (auto st = config->Validate(); !st.ok()) return core::Fail(source + ": " + st.error().message);
  return config;
}

core::Result<MarkerConfig> MarkerConfigFromJson(const nlohmann::json& body,
                                                const std::string& source,
                                                const MarkerConfig& base) {
  auto config = ParseMarkerConfig(body.dump(), source, base);
  if (config.ok()) return config;
  // One line of JSON: "config:1: markers[0].h: ..." -> "config: markers[0].h: ...".
  std::string message = config.error().message;
  if (message.rfind(source + ":1: ", 0) == 0) message.erase(source.size(), 2);
  return core::Fail(message);
}

nlohmann::json ToJson(const MarkerConfig& config) {
  Json markers = Json::array();
  for (const auto& m : config.markers) {
    markers.push_back(Json{{"id", m.id},
                           {"name", m.name},
                           {"h", {m.h_min, m.h_max}},
                           {"s", {m.s_min, m.s_max}},
                           {"v", {m.v_min, m.v_max}},
                           {"min_area", m.min_area_px},
                           {"max_area", m.max_area_px},
                           {"min_circularity", m.min_circularity},
                           {"min_aspect", m.min_aspect},
                           {"max_edge_error", m.max_edge_error_px},
                           {"min_quality", m.min_quality}});
  }
  return Json{{"markers", markers}, {"max_per_id", config.max_per_id}};
}

}  // namespace station::agent
