// Multi-threaded CPU ray caster for DRRs (Joseph's method with empty-space
// skipping).
#pragma once

#include <cstdint>
#include <memory>
#include <mutex>
#include <vector>

#include "ct/drr_renderer.h"

namespace station::ct {

// Casts one ray per pixel from the source recovered from P. Each ray is
// sampled where it crosses the voxel-centre planes of its dominant index axis
// and the samples are trilinear (bilinear within the plane, since the third
// weight is exact), summed with the path length per plane: Joseph, "An
// improved algorithm for reprojecting rays through pixel images", IEEE TMI
// 1(3), 1982. Air (below options.air_threshold_hu) is skipped in 8^3 blocks;
// rays are clipped to the volume box. Rows are spread over threads.
//
// The attenuation volume derived from a Volume is cached (keyed by
// Volume::serial() and the attenuation options; a few volumes are kept), so
// repeated views of one CT pay the conversion once. Thread-safe.
class CpuDrrRenderer : public DrrRenderer {
 public:
  CpuDrrRenderer();
  ~CpuDrrRenderer() override;
  ImageF LineIntegrals(const Volume& volume, const View& view,
                       const DrrOptions& options) const override;
  ImageF LineIntegralsAtPitch(const Volume& volume, const View& view, const DrrOptions& options,
                              int pitch_px) const override;

  struct Prepared;  // padded mu volume and block occupancy (cpu_drr_renderer.cc)

 private:
  std::shared_ptr<const Prepared> Prepare(const Volume& volume, const DrrOptions& options) const;

  mutable std::mutex mutex_;
  mutable std::vector<std::shared_ptr<const Prepared>> cache_;
};

}  // namespace station::ct
