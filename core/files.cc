// JSON codecs for the station's files, with field- and line-precise errors.
#include "core/files.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cctype>
#include <cmath>
#include <set>

#include "core/json_doc.h"

namespace station::core {
namespace {

std::string Ptr(const std::string& base, size_t index) {
  return base + "/" + std::to_string(index);
}

// R must be a rotation: orthonormal with det +1 (to a tolerance that allows
// values printed with ~6 digits).
void CheckRotation(const FieldReader& r, const std::string& ptr, const Eigen::Matrix3d& R) {
  if ((R * R.transpose() - Eigen::Matrix3d::Identity()).norm() > 1e-4 || R.determinant() < 0) {
    r.Fail(ptr, "expected a rotation matrix (orthonormal, determinant +1)");
  }
}

Intrinsics ReadIntrinsics(const FieldReader& r, const Json& cam, const std::string& ptr) {
  Intrinsics in;
  in.width = static_cast<int>(r.Integer(cam, ptr, "width"));
  in.height = static_cast<int>(r.Integer(cam, ptr, "height"));
  if (in.width <= 0 || in.width > 100000) r.Fail(ptr + "/width", "must be between 1 and 100000");
  if (in.height <= 0 || in.height > 100000) r.Fail(ptr + "/height", "must be between 1 and 100000");
  in.K = r.Matrix3(cam, ptr, "K");
  if (in.K(0, 0) <= 0 || in.K(1, 1) <= 0 || in.K(1, 0) != 0 || in.K(2, 0) != 0 || in.K(2, 1) != 0 ||
      std::abs(in.K(2, 2) - 1.0) > 1e-9) {
    r.Fail(ptr + "/K", "expected [[fx,s,cx],[0,fy,cy],[0,0,1]] with fx, fy > 0");
  }
  if (r.Has(cam, "dist")) {
    const Json& d = r.Array(cam, ptr, "dist");
    if (d.size() != 4 && d.size() != 5)
      r.Fail(ptr + "/dist", "expected [k1,k2,p1,p2] or [k1,k2,p1,p2,k3]");
    const Eigen::MatrixXd v = r.Matrix(cam, ptr, "dist", 1, static_cast<int>(d.size()));
    in.distortion = {v(0, 0), v(0, 1), v(0, 2), v(0, 3), d.size() == 5 ? v(0, 4) : 0.0};
  }
  return in;
}

// Which ids a list of numbered points accepts, and what its errors say.
struct IdRule {
  int64_t min_id;
  int64_t max_id;
  const char* range_error;
  const char* noun;  // "duplicate <noun> id N"
};

// The array `key` of `object`: {"id": N, "xyz": [x, y, z]} entries, ids
// within the rule's range and each once.
std::map<int, Eigen::Vector3d> ReadNumberedPoints(const FieldReader& r, const Json& object,
                                                  const std::string& key, const IdRule& rule,
                                                  const std::string& object_ptr = "") {
  const Json& items = r.Array(object, object_ptr, key);
  std::map<int, Eigen::Vector3d> points;
  for (size_t i = 0; i < items.size(); ++i) {
    const std::string ptr = Ptr(object_ptr + "/" + key, i);
    const int64_t id = r.Integer(items[i], ptr, "id");
    if (id < rule.min_id || id > rule.max_id) r.Fail(ptr + "/id", rule.range_error);
    if (points.count(static_cast<int>(id)))
      r.Fail(ptr + "/id", std::string("duplicate ") + rule.noun + " id " + std::to_string(id));
    points[static_cast<int>(id)] = r.Vector3(items[i], ptr, "xyz");
  }
  return points;
}

Json IntrinsicsJson(const std::string& name, const Intrinsics& in, double rms_px) {
  const Distortion& d = in.distortion;
  return Json{{"name", name},
              {"width", in.width},
              {"height", in.height},
              {"K", ToJson(Eigen::MatrixXd(in.K))},
              {"dist", Json::array({d.k1, d.k2, d.p1, d.p2, d.k3})},
              {"rms_px", rms_px}};
}

template <typename T, typename F>
Result<T> ParseAndDecode(std::string_view text, const std::string& source, F&& decode) {
  auto doc = ParseJsonDoc(text, source);
  if (!doc.ok()) return doc.error();
  return DecodeJson<T>(*doc, std::forward<F>(decode));
}

}  // namespace

const Camera* Calibration::Find(std::string_view name) const {
  for (const auto& c : cameras) {
    if (c.name() == name) return &c;
  }
  return nullptr;
}

Result<Calibration> ParseCalibration(std::string_view text, const std::string& source) {
  return ParseAndDecode<Calibration>(text, source, [](const FieldReader& r) {
    const Json& root = r.Root();
    if (!root.is_object()) r.Fail("", "expected an object with \"cameras\"");
    if (r.Has(root, "units") && r.String(root, "", "units") != "mm")
      r.Fail("/units", "only \"mm\" is supported");
    const Json& cams = r.Array(root, "", "cameras");
    if (cams.empty()) r.Fail("/cameras", "needs at least one camera");
    Calibration cal;
    std::set<std::string> names;
    for (size_t i = 0; i < cams.size(); ++i) {
      const std::string ptr = Ptr("/cameras", i);
      const Json& cam = cams[i];
      if (!cam.is_object()) r.Fail(ptr, "expected an object");
      const std::string name = r.String(cam, ptr, "name");
      if (name.empty() || name.size() > 64) r.Fail(ptr + "/name", "must be 1 to 64 characters");
      if (!names.insert(name).second) r.Fail(ptr + "/name", "duplicate camera name '" + name + "'");
      const double rms = r.NumberOr(cam, ptr, "rms_px", 0.0);
      if (r.Has(cam, "P")) {
        const int w = static_cast<int>(r.Integer(cam, ptr, "width"));
        const int h = static_cast<int>(r.Integer(cam, ptr, "height"));
        if (w <= 0 || h <= 0) r.Fail(ptr + "/width", "image size must be positive");
        const Matrix34d P = r.Matrix34(cam, ptr, "P");
        if (std::abs(P.leftCols<3>().determinant()) < 1e-12 * std::pow(P.leftCols<3>().norm(), 3)) {
          r.Fail(ptr + "/P", "projection matrix is singular");
        }
        cal.cameras.push_back(Camera::FromProjection(name, w, h, P, rms));
      } else {
        Intrinsics in = ReadIntrinsics(r, cam, ptr);
        RigidTransform camera_from_world;
        camera_from_world.rotation = r.Matrix3(cam, ptr, "R");
        CheckRotation(r, ptr + "/R", camera_from_world.rotation);
        camera_from_world.translation = r.Vector3(cam, ptr, "t");
        cal.cameras.push_back(Camera::FromModel(name, std::move(in), camera_from_world, rms));
      }
    }
    return cal;
  });
}

std::string EncodeCalibration(const Calibration& calibration) {
  Json cams = Json::array();
  for (const auto& c : calibration.cameras) {
    if (c.has_model()) {
      Json j = IntrinsicsJson(c.name(), c.intrinsics(), c.rms_px());
      j["R"] = ToJson(Eigen::MatrixXd(c.camera_from_world().rotation));
      j["t"] = ToJson(c.camera_from_world().translation);
      cams.push_back(j);
    } else {
      cams.push_back(Json{{"name", c.name()},
                          {"width", c.width()},
                          {"height", c.height()},
                          {"P", ToJson(Eigen::MatrixXd(c.ideal_projection()))},
                          {"rms_px", c.rms_px()}});
    }
  }
  return DumpReadable(Json{{"units", "mm"}, {"cameras", cams}});
}

Result<CameraIntrinsicsFile> ParseCameraIntrinsics(std::string_view text,
                                                   const std::string& source) {
  return ParseAndDecode<CameraIntrinsicsFile>(text, source, [](const FieldReader& r) {
    const Json& root = r.Root();
    CameraIntrinsicsFile f;
    f.name = r.String(root, "", "name");
    if (f.name.empty() || f.name.size() > 64) r.Fail("/name", "must be 1 to 64 characters");
    f.intrinsics = ReadIntrinsics(r, root, "");
    f.rms_px = r.NumberOr(root, "", "rms_px", 0.0);
    return f;
  });
}

std::string EncodeCameraIntrinsics(const CameraIntrinsicsFile& file) {
  return DumpReadable(IntrinsicsJson(file.name, file.intrinsics, file.rms_px));
}

namespace {

// The optional "shaft" of a tool: {"axis":[x,y,z],"length_mm","diameter_mm"},
// the axis normalised. `ptr`: the shaft's JSON pointer, for errors.
ToolShaft ReadShaft(const FieldReader& r, const Json& shaft, const std::string& ptr) {
  ToolShaft out;
  const Eigen::Vector3d axis = r.Vector3(shaft, ptr, "axis");
  if (!(axis.norm() > 1e-9)) r.Fail(ptr + "/axis", "must be a non-zero direction");
  out.axis = axis.normalized();
  out.length_mm = r.Number(shaft, ptr, "length_mm");
  out.diameter_mm = r.Number(shaft, ptr, "diameter_mm");
  if (!(out.length_mm > 0) || out.length_mm > 10000)
    r.Fail(ptr + "/length_mm", "must be in (0, 10000] mm");
  if (!(out.diameter_mm > 0) || out.diameter_mm > 1000)
    r.Fail(ptr + "/diameter_mm", "must be in (0, 1000] mm");
  return out;
}

// One tool object (section 4, with the section 6 options) at pointer `ptr`.
ToolDefinition ReadTool(const FieldReader& r, const Json& object, const std::string& ptr) {
  ToolDefinition tool;
  tool.name = r.String(object, ptr, "name");
  if (tool.name.empty() || tool.name.size() > 64)
    r.Fail(ptr + "/name", "must be 1 to 64 characters");
  tool.markers_in_tool =
      ReadNumberedPoints(r, object, "markers", {1, 255, "marker id must be 1..255", "marker"}, ptr);
  if (tool.markers_in_tool.size() < 3) r.Fail(ptr + "/markers", "a tool needs at least 3 markers");
  std::vector<Eigen::Vector3d> pts;
  for (const auto& [id, p] : tool.markers_in_tool) pts.push_back(p);
  if (!FitRigidTransform(pts, pts).ok())
    r.Fail(ptr + "/markers", "markers are collinear: the pose would be ambiguous");
  tool.tip_in_tool = r.Vector3(object, ptr, "tip");
  if (r.Has(object, "shaft"))
    tool.shaft = ReadShaft(r, r.Object(object, ptr, "shaft"), ptr + "/shaft");
  if (r.Has(object, "material")) {
    tool.material = r.String(object, ptr, "material");
    if (tool.material.size() > 64) r.Fail(ptr + "/material", "must be at most 64 characters");
  }
  if (r.Has(object, "role")) {
    tool.role = r.String(object, ptr, "role");
    // "instrument" is the default spelled out.
    if (tool.role == "instrument") tool.role.clear();
    if (!tool.role.empty() && !tool.is_reference())
      r.Fail(ptr + "/role", "must be \"reference\" or \"instrument\"");
  }
  return tool;
}

Json ToolObject(const ToolDefinition& tool) {
  Json markers = Json::array();
  for (const auto& [id, p] : tool.markers_in_tool)
    markers.push_back(Json{{"id", id}, {"xyz", ToJson(p)}});
  Json out{{"name", tool.name}, {"markers", markers}, {"tip", ToJson(tool.tip_in_tool)}};
  if (tool.shaft) {
    out["shaft"] = {{"axis", ToJson(tool.shaft->axis)},
                    {"length_mm", tool.shaft->length_mm},
                    {"diameter_mm", tool.shaft->diameter_mm}};
  }
  if (!tool.material.empty()) out["material"] = tool.material;
  if (!tool.role.empty()) out["role"] = tool.role;
  return out;
}

}  // namespace

Result<ToolDefinition> ParseTool(std::string_view text, const std::string& source) {
  return ParseAndDecode<ToolDefinition>(
      text, source, [](const FieldReader& r) { return ReadTool(r, r.Root(), ""); });
}

Result<std::vector<ToolDefinition>> ParseToolSet(std::string_view text, const std::string& source) {
  return ParseAndDecode<std::vector<ToolDefinition>>(text, source, [](const FieldReader& r) {
    const Json& root = r.Root();
    if (!r.Has(root, "tools")) return std::vector<ToolDefinition>{ReadTool(r, root, "")};
    const Json& items = r.Array(root, "", "tools");
    if (items.empty() || items.size() > kMaxTools)
      r.Fail("/tools", "must hold 1 to " + std::to_string(kMaxTools) + " tools");
    std::vector<ToolDefinition> tools;
    std::set<std::string> names;
    int references = 0;
    for (size_t i = 0; i < items.size(); ++i) {
      const std::string ptr = Ptr("/tools", i);
      if (!items[i].is_object()) r.Fail(ptr, "expected a tool object");
      tools.push_back(ReadTool(r, items[i], ptr));
      // Poses name their tool (spec section 6): two tools of one name could not be told apart.
      if (!names.insert(tools.back().name).second)
        r.Fail(ptr + "/name", "duplicate tool name '" + tools.back().name + "'");
      // The registration follows one phantom: two references would disagree.
      if (tools.back().is_reference() && ++references > 1)
        r.Fail(ptr + "/role", "only one tool may be the reference");
    }
    return tools;
  });
}

std::string EncodeToolSet(const std::vector<ToolDefinition>& tools) {
  // One tool keeps the single-tool form that every reader of tool.json takes.
  if (tools.size() == 1) return EncodeTool(tools.front());
  Json items = Json::array();
  for (const auto& t : tools) items.push_back(ToolObject(t));
  return DumpReadable(Json{{"tools", items}});
}

std::string EncodeTool(const ToolDefinition& tool) { return DumpReadable(ToolObject(tool)); }

Result<PointSet> ParsePointSet(std::string_view text, const std::string& source) {
  return ParseAndDecode<PointSet>(text, source, [](const FieldReader& r) {
    PointSet set;
    set.points =
        ReadNumberedPoints(r, r.Root(), "points", {0, 1000000, "id out of range", "point"});
    return set;
  });
}

std::string EncodePointSet(const PointSet& set) {
  Json pts = Json::array();
  for (const auto& [id, p] : set.points) pts.push_back(Json{{"id", id}, {"xyz", ToJson(p)}});
  return DumpReadable(Json{{"points", pts}});
}

Result<PointObservations> ParsePointObservations(std::string_view text, const std::string& source) {
  return ParseAndDecode<PointObservations>(text, source, [](const FieldReader& r) {
    const Json& root = r.Root();
    PointObservations obs;
    obs.camera = r.String(root, "", "camera");
    if (obs.camera.empty() || obs.camera.size() > 64)
      r.Fail("/camera", "must be 1 to 64 characters");
    obs.width = static_cast<int>(r.Integer(root, "", "width"));
    obs.height = static_cast<int>(r.Integer(root, "", "height"));
    if (obs.width <= 0 || obs.height <= 0) r.Fail("/width", "image size must be positive");
    const Json& pts = r.Array(root, "", "points");
    for (size_t i = 0; i < pts.size(); ++i) {
      const std::string ptr = Ptr("/points", i);
      const int64_t id = r.Integer(pts[i], ptr, "id");
      if (obs.points.count(static_cast<int>(id)))
        r.Fail(ptr + "/id", "duplicate point id " + std::to_string(id));
      const Eigen::Vector2d uv(r.Number(pts[i], ptr, "u"), r.Number(pts[i], ptr, "v"));
      if (uv.x() < -0.5 || uv.y() < -0.5 || uv.x() > obs.width - 0.5 || uv.y() > obs.height - 0.5) {
        r.Fail(ptr, "pixel lies outside the " + std::to_string(obs.width) + "x" +
                        std::to_string(obs.height) + " image");
      }
      obs.points[static_cast<int>(id)] = uv;
    }
    return obs;
  });
}

std::string EncodePointObservations(const PointObservations& obs) {
  Json pts = Json::array();
  for (const auto& [id, uv] : obs.points)
    pts.push_back(Json{{"id", id}, {"u", uv.x()}, {"v", uv.y()}});
  return DumpReadable(
      Json{{"camera", obs.camera}, {"width", obs.width}, {"height", obs.height}, {"points", pts}});
}

Result<Registration> ParseRegistration(std::string_view text, const std::string& source) {
  return ParseAndDecode<Registration>(text, source, [](const FieldReader& r) {
    const Json& root = r.Root();
    Registration reg;
    const Json& t = r.Object(root, "", "ct_from_world");
    reg.ct_from_world.rotation = r.Matrix3(t, "/ct_from_world", "R");
    CheckRotation(r, "/ct_from_world/R", reg.ct_from_world.rotation);
    reg.ct_from_world.translation = r.Vector3(t, "/ct_from_world", "t");
    reg.fre_mm = r.NumberOr(root, "", "fre_mm", 0.0);
    if (r.Has(root, "ct_from_reference")) {
      const Json& ref = r.Object(root, "", "ct_from_reference");
      RigidTransform ct_from_reference;
      ct_from_reference.rotation = r.Matrix3(ref, "/ct_from_reference", "R");
      CheckRotation(r, "/ct_from_reference/R", ct_from_reference.rotation);
      ct_from_reference.translation = r.Vector3(ref, "/ct_from_reference", "t");
      reg.ct_from_reference = ct_from_reference;
    }
    if (r.Has(root, "points")) {
      const Json& pts = r.Array(root, "", "points");
      for (size_t i = 0; i < pts.size(); ++i) {
        const std::string ptr = Ptr("/points", i);
        RegistrationPoint p;
        p.id = static_cast<int>(r.Integer(pts[i], ptr, "id"));
        p.ct = r.Vector3(pts[i], ptr, "ct");
        p.world = r.Vector3(pts[i], ptr, "world");
        p.error_mm = r.NumberOr(pts[i], ptr, "error_mm", 0.0);
        reg.points.push_back(p);
      }
    }
    return reg;
  });
}

nlohmann::json RegistrationToJson(const Registration& reg) {
  Json pts = Json::array();
  for (const auto& p : reg.points) {
    pts.push_back(Json{
        {"id", p.id}, {"ct", ToJson(p.ct)}, {"world", ToJson(p.world)}, {"error_mm", p.error_mm}});
  }
  const auto transform = [](const RigidTransform& t) {
    return Json{{"R", ToJson(Eigen::MatrixXd(t.rotation))}, {"t", ToJson(t.translation)}};
  };
  Json out{
      {"ct_from_world", transform(reg.ct_from_world)}, {"fre_mm", reg.fre_mm}, {"points", pts}};
  if (reg.ct_from_reference) out["ct_from_reference"] = transform(*reg.ct_from_reference);
  return out;
}

std::string EncodeRegistration(const Registration& reg) {
  return DumpReadable(RegistrationToJson(reg));
}

Result<std::vector<FrameMessage>> ParseFrameRecording(std::string_view text,
                                                      const std::string& source) {
  std::vector<FrameMessage> frames;
  int line_no = 0;
  for (size_t start = 0; start < text.size();) {
    const size_t end = std::min(text.find('\n', start), text.size());
    const std::string_view line = text.substr(start, end - start);
    start = end + 1;
    ++line_no;
    if (line.find_first_not_of(" \t\r") == std::string_view::npos) continue;
    auto msg = ParseAgentMessage(line);
    if (!msg.ok()) return Fail(source + ":" + std::to_string(line_no) + ": " + msg.error().message);
    if (auto* frame = std::get_if<FrameMessage>(&*msg)) frames.push_back(std::move(*frame));
  }
  return frames;
}

std::string PlusFrameName(const std::string& tool_name) {
  std::string out;
  bool word_start = true;
  for (unsigned char c : tool_name) {
    if (!std::isalnum(c)) {
      word_start = true;
      continue;
    }
    out.push_back(static_cast<char>(word_start ? std::toupper(c) : c));
    word_start = false;
  }
  return out.empty() ? "Tool" : out;
}

}  // namespace station::core
