// Calibration card codec and writer.
#include "calib/card.h"

#include <sodium.h>

#include <array>
#include <chrono>
#include <ctime>

#include "core/io/file_io.h"
#include "core/json_doc.h"

namespace station::calib {

std::filesystem::path CardPathFor(const std::filesystem::path& output) {
  std::string name = output.filename().string();
  constexpr std::string_view kJson = ".json";
  if (name.size() > kJson.size() &&
      name.compare(name.size() - kJson.size(), kJson.size(), kJson) == 0) {
    name.resize(name.size() - kJson.size());
  }
  return output.parent_path() / (name + ".card.json");
}

std::string Sha256OfFile(const std::filesystem::path& path) {
  auto text = core::ReadTextFile(path);
  if (!text.ok()) return "";
  std::array<unsigned char, crypto_hash_sha256_BYTES> digest{};
  crypto_hash_sha256(digest.data(), reinterpret_cast<const unsigned char*>(text->data()),
                     text->size());
  std::string hex(2 * digest.size() + 1, '\0');
  sodium_bin2hex(hex.data(), hex.size(), digest.data(), digest.size());
  hex.pop_back();  // the terminating NUL
  return hex;
}

std::string NowUtcIso8601() {
  const std::time_t now = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
  std::tm tm{};
  gmtime_r(&now, &tm);
  char buf[32];
  std::strftime(buf, sizeof(buf), "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

std::string EncodeCard(const CalibrationCard& card) {
  using core::Json;
  Json inputs = Json::array();
  for (const auto& in : card.inputs)
    inputs.push_back({{"role", in.role}, {"path", in.path}, {"sha256", in.sha256}});
  Json cameras = Json::array();
  for (const auto& c : card.cameras) {
    cameras.push_back({{"name", c.name},
                       {"rms_px", c.rms_px},
                       {"observations", c.observations},
                       {"max_rms_px", c.max_rms_px},
                       {"pass", c.pass}});
  }
  Json j{{"card_version", 1},
         {"command", card.command},
         {"created_utc", card.created_utc},
         {"output", card.output},
         {"inputs", inputs},
         {"cameras", cameras},
         {"metrics", card.metrics},
         {"thresholds", card.thresholds},
         {"pass", card.pass},
         {"summary", card.summary}};
  return j.dump(2) + "\n";
}

core::Result<CalibrationCard> ParseCard(const std::string& text, const std::string& source) {
  auto doc = core::ParseJsonDoc(text, source);
  if (!doc.ok()) return doc.error();
  return core::DecodeJson<CalibrationCard>(*doc, [](const core::FieldReader& r) {
    const core::Json& root = r.Root();
    if (r.Integer(root, "", "card_version") != 1)
      r.Fail("/card_version", "only version 1 is known");
    CalibrationCard card;
    card.command = r.String(root, "", "command");
    card.created_utc = r.String(root, "", "created_utc");
    card.output = r.String(root, "", "output");
    const core::Json& inputs = r.Array(root, "", "inputs");
    for (size_t i = 0; i < inputs.size(); ++i) {
      const std::string p = "/inputs/" + std::to_string(i);
      card.inputs.push_back({r.String(inputs[i], p, "role"), r.String(inputs[i], p, "path"),
                             r.String(inputs[i], p, "sha256")});
    }
    const core::Json& cams = r.Array(root, "", "cameras");
    for (size_t i = 0; i < cams.size(); ++i) {
      const std::string p = "/cameras/" + std::to_string(i);
      CardCamera c;
      c.name = r.String(cams[i], p, "name");
      c.rms_px = r.Number(cams[i], p, "rms_px");
      c.observations = static_cast<int>(r.Integer(cams[i], p, "observations"));
      c.max_rms_px = r.Number(cams[i], p, "max_rms_px");
      if (!cams[i].contains("pass") || !cams[i]["pass"].is_boolean())
        r.Fail(p + "/pass", "expected true or false");
      c.pass = cams[i]["pass"].get<bool>();
      card.cameras.push_back(c);
    }
    for (const char* key : {"metrics", "thresholds"}) {
      const core::Json& m = r.Object(root, "", key);
      auto& dst = std::string(key) == "metrics" ? card.metrics : card.thresholds;
      for (auto it = m.begin(); it != m.end(); ++it)
        dst[it.key()] = r.Number(m, std::string("/") + key, it.key());
    }
    if (!root.contains("pass") || !root["pass"].is_boolean())
      r.Fail("/pass", "expected true or false");
    card.pass = root["pass"].get<bool>();
    const core::Json& summary = r.Array(root, "", "summary");
    for (size_t i = 0; i < summary.size(); ++i) {
      if (!summary[i].is_string()) r.Fail("/summary/" + std::to_string(i), "expected a string");
      card.summary.push_back(summary[i].get<std::string>());
    }
    return card;
  });
}

core::Status WriteCard(const CalibrationCard& card) {
  return core::WriteFileAtomic(CardPathFor(card.output), EncodeCard(card));
}

}  // namespace station::calib
