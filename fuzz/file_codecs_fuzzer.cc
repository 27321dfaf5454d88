// Fuzzes the station's file codecs (core/files.h): calibration, camera
// intrinsics, tool, point set (frame.json), observations, registration and
// frame recordings. Every codec sees every input (so one corpus of real
// files serves all); a decoded value must encode to text that decodes again
// and encodes the same.
#include <cstddef>
#include <cstdint>
#include <string>

#include "core/files.h"
#include "fuzz/fuzz_check.h"

namespace {

namespace core = station::core;

template <typename Parse, typename Encode>
void CheckCodec(std::string_view text, const char* name, Parse parse, Encode encode) {
  const auto first = parse(text, name);
  if (!first.ok()) {
    FUZZ_CHECK(!first.error().message.empty(), std::string(name) + ": empty error");
    return;
  }
  const std::string again = encode(*first);
  const auto second = parse(again, name);
  FUZZ_CHECK(second.ok(), std::string(name) + ": re-encoded file does not decode: " +
                              second.error().message + "\n" + again);
  FUZZ_CHECK(encode(*second) == again, std::string(name) + ": encoding is not stable\n" + again);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string_view text = station::fuzz::AsText(data, size);
  CheckCodec(text, "calibration.json", core::ParseCalibration, core::EncodeCalibration);
  CheckCodec(text, "left.cam.json", core::ParseCameraIntrinsics, core::EncodeCameraIntrinsics);
  CheckCodec(text, "tool.json", core::ParseTool, core::EncodeTool);
  CheckCodec(text, "frame.json", core::ParsePointSet, core::EncodePointSet);
  CheckCodec(text, "left.obs.json", core::ParsePointObservations, core::EncodePointObservations);
  CheckCodec(text, "registration.json", core::ParseRegistration, core::EncodeRegistration);
  const auto frames = core::ParseFrameRecording(text, "rec.jsonl");
  if (frames.ok()) {
    std::string again;
    for (const auto& frame : *frames) again += core::Encode(frame) + "\n";
    const auto second = core::ParseFrameRecording(again, "rec.jsonl");
    FUZZ_CHECK(second.ok() && second->size() == frames->size(),
               "re-encoded recording does not decode");
  }
  return 0;
}
