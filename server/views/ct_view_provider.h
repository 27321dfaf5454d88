// C-arm views of a CT for the server (/api/views): the preset views' P in the
// tracking world (through the CT registration) and their DRR JPEGs, rendered
// once in the background and cached; any other angle on request.
#pragma once

#include <Eigen/Core>
#include <atomic>
#include <list>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "core/files.h"
#include "core/result.h"
#include "core/rigid_transform.h"
#include "ct/carm_geometry.h"
#include "ct/cpu_drr_renderer.h"
#include "ct/metal_composite.h"
#include "ct/volume.h"
#include "server/view_provider.h"

namespace station::server::views {

struct CtViewOptions {
  int width = 512;
  int height = 512;
  int jpeg_quality = 88;
  std::vector<ct::ViewSpec> presets = ct::DefaultPresets();
  ct::CarmGeometry geometry;
  ct::DrrOptions drr;
  // C-arm isocentre in CT LPS mm; default: the centroid of bone (see
  // DefaultIsocentre), which for a pelvis CT is the hip region.
  std::optional<Eigen::Vector3d> isocentre_mm;
  // RenderJpeg renders at angles rounded to this step and keeps the last
  // `render_cache_entries` images: a repeated angle costs no render.
  double render_step_deg = 0.1;
  size_t render_cache_entries = 64;
  // Shots (realistic mode) composite the tools into each view's line
  // integrals, kept for the views rendered last up to this many bytes (5
  // bytes a pixel with the kept image: 1.25 MiB at 512^2; the newest view
  // is always kept).
  size_t integral_cache_bytes = size_t{24} << 20;
  ct::CompositeOptions composite;
  // Previews (a trainee moving the C-arm asks render.jpg for each frame at
  // 256^2): images no larger than preview_max_side a side cast rays at least
  // every preview_ray_pitch_px pixels (DrrOptions::ray_pitch_px), so a frame
  // stays within ~15 ms on 2 cores (bench/carm_preview_bench.cc).
  int preview_max_side = 256;
  int preview_ray_pitch_px = 2;
  // ... and sample a copy of the CT averaged to about the spacing of those
  // rays at the isocentre (ct::DownsampleVolume; the head CT's 0.96 mm
  // voxels become 1.9 mm in-plane, a 3 mm pelvis is kept as is): half the
  // planes per ray and a quarter of the memory to read. Bigger images (the
  // full image on release) always render the CT itself.
  bool preview_downsample = true;

  core::Status Validate() const;
};

// Centroid of the voxels between 200 and 1500 HU (cortical and trabecular
// bone, not metal implants); the volume's centre if it has none.
Eigen::Vector3d DefaultIsocentre(const ct::Volume& volume);

// Without a registration the station places the CT so that the point the
// cameras look at (the least-squares meeting point of their optical axes)
// lands on the isocentre, with world +z (up) towards the patient's anterior
// and world +y towards superior: the phantom lying supine in the workspace.
core::RigidTransform DefaultCtFromWorld(const core::Calibration& calibration,
                                        const Eigen::Vector3d& isocentre_mm);

// Thread-safe. Rendering runs on the caller's thread (HTTP worker pool) or the
// provider's own background thread, never on an I/O thread.
class CtViewProvider : public ViewProvider {
 public:
  static core::Result<std::shared_ptr<CtViewProvider>> Create(ct::Volume volume,
                                                              core::RigidTransform ct_from_world,
                                                              CtViewOptions options);
  ~CtViewProvider() override;

  // Renders every preset on a background thread, logging progress.
  void StartPresetRendering();
  // Blocks until the presets are rendered (tests, benchmarks).
  void WaitForPresets();

  std::vector<ViewInfo> Views() const override;
  core::Result<std::string> ViewImageJpeg(const std::string& id) const override;
  core::Result<std::string> RenderJpeg(double orbital_deg, double angular_deg) const override;
  core::Result<ViewInfo> RenderInfo(const RenderRequest& request) const override;
  core::Result<std::string> RenderSizedJpeg(const RenderRequest& request) const override;
  // The view's kept line integrals (rendered on a miss) plus each tool's
  // shaft as metal (ct::CompositeFluoroscopy): about 1 ms at 512^2 once the
  // view is kept. Error: unknown material, unknown view (NotFound).
  core::Result<std::string> ShotJpeg(const ShotRequest& request,
                                     const std::vector<ShotTool>& tools) const override;
  // Line-integral renders (misses of the integral cache), for tests.
  int64_t integral_renders() const { return integral_renders_.load(); }

  // The angle RenderJpeg renders for a requested one (render_step_deg).
  double RoundRenderAngle(double angle_deg) const;
  // Renders done by RenderJpeg (cache misses), for tests and metrics.
  int64_t renders() const { return renders_.load(); }

  // A new CT registration (e.g. solved live): the views' P follow it.
  void SetCtFromWorld(const core::RigidTransform& ct_from_world);
  core::RigidTransform ct_from_world() const;
  const Eigen::Vector3d& isocentre_mm() const { return isocentre_mm_; }

 private:
  CtViewProvider(ct::Volume volume, core::RigidTransform ct_from_world, CtViewOptions options,
                 Eigen::Vector3d isocentre_mm);
  core::Result<std::string> RenderView(const ct::View& view) const;
  // The view's line integrals, from the cache or rendered (and kept).
  std::shared_ptr<const ct::ViewIntegrals> Integrals(const ct::View& view) const;
  // The shot's tools as cylinders in CT coordinates.
  core::Result<std::vector<ct::MetalCylinder>> Cylinders(const std::vector<ShotTool>& tools) const;
  // The DRR options of a view: options_.drr, coarser rays for previews.
  ct::DrrOptions DrrFor(const ct::View& view) const;
  // The C-arm view of a request (P in CT coordinates); error: out of range.
  core::Result<ct::View> RequestedView(const RenderRequest& request) const;

  // The volume a view renders: the preview copy for previews, if any.
  const ct::Volume& VolumeFor(const ct::View& view) const;

  const ct::Volume volume_;
  const CtViewOptions options_;
  // Previews' coarser copy of volume_ (CtViewOptions::preview_downsample);
  // empty when the CT is no finer than the previews' rays.
  std::optional<ct::Volume> preview_volume_;
  const Eigen::Vector3d isocentre_mm_;
  std::vector<ct::View> views_;  // presets, P in CT coordinates
  ct::CpuDrrRenderer renderer_;

  mutable std::mutex mutex_;
  core::RigidTransform ct_from_world_;
  mutable std::map<std::string, std::string> jpeg_cache_;
  // RenderJpeg's images by rounded angles, newest at the front. The DRR is
  // in CT coordinates, so a new registration leaves them valid.
  struct Rendered {
    double orbital_deg, angular_deg;
    int width, height;
    std::string jpeg;
  };
  mutable std::list<Rendered> render_cache_;
  mutable std::atomic<int64_t> renders_{0};
  // Line integrals of the views rendered last, newest at the front (CT
  // coordinates too), keyed by angles and size.
  mutable std::list<std::shared_ptr<const ct::ViewIntegrals>> integral_cache_;
  mutable std::atomic<int64_t> integral_renders_{0};
  std::thread preset_thread_;
};

}  // namespace station::server::views
