// Codecs for the station's files (spec section 4): calibration, camera
// intrinsics (.cam.json), tool, point sets (frame.json), point observations
// (.obs.json), registration and frame recordings (*.jsonl). Pure: text in,
// values out, and back.
#pragma once

#include <Eigen/Core>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/camera.h"
#include "core/protocol.h"
#include "core/registration.h"
#include "core/result.h"
#include "core/rigid_fit.h"
#include "core/rigid_transform.h"

namespace station::core {

struct Calibration {
  std::vector<Camera> cameras;
  const Camera* Find(std::string_view name) const;
};

// `source` names the input in errors ("calibration.json:12: cameras[0].K: ...").
Result<Calibration> ParseCalibration(std::string_view text, const std::string& source);
std::string EncodeCalibration(const Calibration& calibration);

// One camera's intrinsics as in a `.cam.json` (a calibration camera entry
// without R and t).
struct CameraIntrinsicsFile {
  std::string name;
  Intrinsics intrinsics;
  double rms_px = 0.0;
};
Result<CameraIntrinsicsFile> ParseCameraIntrinsics(std::string_view text,
                                                   const std::string& source);
std::string EncodeCameraIntrinsics(const CameraIntrinsicsFile& file);

Result<ToolDefinition> ParseTool(std::string_view text, const std::string& source);
std::string EncodeTool(const ToolDefinition& tool);

// A tool file holding a set (spec section 6): {"tools":[TOOL, ...]}, each as
// ParseTool takes it, names unique; a single-tool file is a set of one.
// Tools may share marker ids (an id is a colour class).
constexpr size_t kMaxTools = 16;
Result<std::vector<ToolDefinition>> ParseToolSet(std::string_view text, const std::string& source);
// A tool's frame name as PLUS and OpenIGTLink spell it: "probe" -> "Probe",
// "hook probe" -> "HookProbe" ("Tool" when nothing alphanumeric is left);
// ProbeToTracker and the .seq.mha columns are built from it.
std::string PlusFrameName(const std::string& tool_name);
// One tool: the single-tool form (EncodeTool); several: {"tools":[...]}.
std::string EncodeToolSet(const std::vector<ToolDefinition>& tools);

// frame.json and the point files of `calib register`: ids are unique.
struct PointSet {
  std::map<int, Eigen::Vector3d> points;
};
Result<PointSet> ParsePointSet(std::string_view text, const std::string& source);
std::string EncodePointSet(const PointSet& set);

// *.obs.json: one camera's pixel observations of numbered points.
struct PointObservations {
  std::string camera;
  int width = 0;
  int height = 0;
  std::map<int, Eigen::Vector2d> points;
};
Result<PointObservations> ParsePointObservations(std::string_view text, const std::string& source);
std::string EncodePointObservations(const PointObservations& obs);

// registration.json (spec section 4); RegistrationToJson is the same content
// as a JSON value, for answers that add fields to it.
Result<Registration> ParseRegistration(std::string_view text, const std::string& source);
std::string EncodeRegistration(const Registration& registration);
nlohmann::json RegistrationToJson(const Registration& registration);

// *.jsonl recordings: one agent message per line, cameras mixed, in arrival
// order. Returns the frame messages in order. Blank lines and the other
// agent messages (hello, pong, preview: an agent's own recording may hold
// them) are skipped; a line that is no valid agent message is an error
// naming it ("rec.jsonl:12: frame: ...").
Result<std::vector<FrameMessage>> ParseFrameRecording(std::string_view text,
                                                      const std::string& source);

}  // namespace station::core
