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
// 1(3), 1982. Rays are clipped to the volume box and marched in packets of
// 16 neighbouring rays of a row, plane by plane (AVX2 gathers where the CPU
// has them; neighbouring rays read neighbouring voxels); air (below
// options.air_threshold_hu) is skipped in 8^3 blocks that no ray of the
// packet can read attenuation from. mu is stored as uint16 scaled to the
// volume's largest mu (rounding below 1/131070 of it per voxel). Rows are
// spread over threads.
//
// The attenuation volume derived from a Volume is cached (keyed by
// Volume::serial() and the attenuation options; a few volumes are kept), so
// repeated views of one CT pay the conversion once. Thread-safe.
class CpuDrrRenderer : public DrrRenderer {
 public:
  // use_simd false forces the portable scalar kernel (tests compare the two);
  // otherwise AVX2 is used where the CPU has it.
  explicit CpuDrrRenderer(bool use_simd = true);
  ~CpuDrrRenderer() override;
  ImageF LineIntegrals(const Volume& volume, const View& view,
                       const DrrOptions& options) const override;
  ImageF LineIntegralsAtPitch(const Volume& volume, const View& view, const DrrOptions& options,
                              int pitch_px) const override;

  struct Prepared;  // padded mu volume and block occupancy (cpu_drr_renderer.cc)

 private:
  std::shared_ptr<const Prepared> Prepare(const Volume& volume, const DrrOptions& options) const;

  bool use_simd_ = true;
  mutable std::mutex mutex_;
  mutable std::vector<std::shared_ptr<const Prepared>> cache_;
};

}  // namespace station::ct
