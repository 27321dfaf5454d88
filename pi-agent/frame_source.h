// Where frames come from: a camera device, a video file, an image folder or
// the rendered synthetic scene, behind one small interface.
#pragma once

#include <cstdint>
#include <memory>
#include <opencv2/core.hpp>
#include <optional>
#include <string>

#include "core/result.h"

namespace station::agent {

struct Frame {
  cv::Mat bgr;             // CV_8UC3
  int64_t index = 0;       // 0, 1, 2, ... in capture order
  int64_t capture_us = 0;  // capture instant on the agent's monotonic clock (core::SteadyNowUs)
};

// Not thread-safe: one thread reads frames.
class FrameSource {
 public:
  virtual ~FrameSource() = default;
  // The next frame; nullopt at the end of a finite source (file, folder,
  // `sim:` with frames=N). Errors are one line ("camera /dev/video0: read failed").
  virtual core::Result<std::optional<Frame>> Next() = 0;
  virtual int width() const = 0;
  virtual int height() const = 0;
  virtual double fps() const = 0;
  virtual std::string Describe() const = 0;
};

struct SourceOptions {
  // For camera devices: requested capture mode (0 = the device's default).
  int width = 0;
  int height = 0;
  double fps = 0;
  // Files, folders and `sim:` deliver frames at their fps (like a camera)
  // when true, else as fast as they are read.
  bool paced = false;
  // Camera name used by `sim:` to pick the camera of its calibration when
  // the spec names none.
  std::string camera = "left";
};

// Opens SOURCE as the CLI takes it:
//   sim:[key=value,...]    the synthetic scene (see SyntheticFrameSource)
//   /dev/videoN or N       a V4L2 camera device
//   a folder               its *.png / *.jpg / *.jpeg files, sorted by name
//   any other file         a video file
core::Result<std::unique_ptr<FrameSource>> OpenFrameSource(const std::string& spec,
                                                           const SourceOptions& options);

}  // namespace station::agent
