// CT-backed C-arm views: presets rendered in the background, P via registration.
#include "server/views/ct_view_provider.h"

#include <spdlog/spdlog.h>

#include <Eigen/Dense>
#include <algorithm>
#include <chrono>
#include <cmath>

#include "core/io/clock.h"
#include "ct/downsample.h"
#include "ct/jpeg.h"

namespace station::server::views {

core::Status CtViewOptions::Validate() const {
  if (width < 16 || width > 4096 || height < 16 || height > 4096) {
    return core::Fail("view size must be 16..4096 pixels, got " + std::to_string(width) + "x" +
                      std::to_string(height));
  }
  if (jpeg_quality < 1 || jpeg_quality > 100) return core::Fail("JPEG quality must be 1..100");
  if (presets.empty()) return core::Fail("at least one C-arm preset is needed");
  STATION_RETURN_IF_ERROR(composite.Validate());
  if (!(render_step_deg > 0 && render_step_deg <= 5))
    return core::Fail("render_step_deg must be in (0, 5] degrees");
  if (preview_ray_pitch_px < 1 || preview_ray_pitch_px > 8)
    return core::Fail("preview_ray_pitch_px must be 1..8");
  STATION_RETURN_IF_ERROR(geometry.Validate());
  return drr.Validate();
}

Eigen::Vector3d DefaultIsocentre(const ct::Volume& volume) {
  const Eigen::Vector3i d = volume.dims();
  const Eigen::Affine3d patient_from_index = volume.PatientFromIndex();
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  double count = 0;
  for (int k = 0; k < d.z(); ++k) {
    for (int j = 0; j < d.y(); ++j) {
      for (int i = 0; i < d.x(); ++i) {
        const float hu = volume.At(i, j, k);
        if (hu >= 200.0f && hu <= 1500.0f) {
          sum += Eigen::Vector3d(i, j, k);
          count += 1;
        }
      }
    }
  }
  if (count == 0) return volume.CentreMm();
  return patient_from_index * (sum / count);
}

core::RigidTransform DefaultCtFromWorld(const core::Calibration& calibration,
                                        const Eigen::Vector3d& isocentre_mm) {
  // Least-squares point nearest to every camera's optical axis:
  // sum_i (I - a_i a_i^T) x = sum_i (I - a_i a_i^T) c_i.
  Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  for (const auto& cam : calibration.cameras) {
    const Eigen::Vector3d c = cam.CentreInWorld();
    const Eigen::Matrix3d M = cam.ideal_projection().leftCols<3>();
    const Eigen::Vector3d axis = M.row(2).transpose().normalized();
    const Eigen::Matrix3d proj = Eigen::Matrix3d::Identity() - axis * axis.transpose();
    A += proj;
    b += proj * c;
  }
  const Eigen::Vector3d centre = calibration.cameras.size() >= 2
                                     ? Eigen::Vector3d(A.ldlt().solve(b))
                                     : Eigen::Vector3d::Zero();
  core::RigidTransform ct_from_world;
  // Columns: world x -> patient left (+x LPS), world y -> superior (+z),
  // world z (up) -> anterior (-y).
  ct_from_world.rotation << 1, 0, 0, 0, 0, -1, 0, 1, 0;
  ct_from_world.translation = isocentre_mm - ct_from_world.rotation * centre;
  return ct_from_world;
}

core::Result<std::shared_ptr<CtViewProvider>> CtViewProvider::Create(
    ct::Volume volume, core::RigidTransform ct_from_world, CtViewOptions options) {
  if (auto s = options.Validate(); !s.ok()) return core::Fail("C-arm views: " + s.error().message);
  const Eigen::Vector3d iso =
      options.isocentre_mm ? *options.isocentre_mm : DefaultIsocentre(volume);
  return std::shared_ptr<CtViewProvider>(
      new CtViewProvider(std::move(volume), ct_from_world, std::move(options), iso));
}

CtViewProvider::CtViewProvider(ct::Volume volume, core::RigidTransform ct_from_world,
                               CtViewOptions options, Eigen::Vector3d isocentre_mm)
    : volume_(std::move(volume)),
      options_(std::move(options)),
      isocentre_mm_(isocentre_mm),
      ct_from_world_(ct_from_world) {
  for (const auto& spec : options_.presets) {
    views_.push_back(
        ct::MakeView(options_.geometry, spec, isocentre_mm_, options_.width, options_.height));
  }
  if (options_.preview_downsample) {
    // Spacing of the finest previews' rays at the isocentre (magnification
    // sdd / sid from there to the detector).
    const ct::CarmGeometry& g = options_.geometry;
    const double ray_mm = options_.preview_ray_pitch_px * g.detector_mm /
                          options_.preview_max_side * g.sid_mm / g.sdd_mm;
    const Eigen::Vector3i factors = ct::DownsampleFactors(volume_, ray_mm);
    if (factors.maxCoeff() > 1) {
      const auto start = std::chrono::steady_clock::now();
      preview_volume_.emplace(ct::DownsampleVolume(volume_, factors));
      spdlog::info("C-arm previews: CT averaged {}x{}x{} ({:.0f} ms)", factors.x(), factors.y(),
                   factors.z(), core::MsSince(start));
    }
  }
}

const ct::Volume& CtViewProvider::VolumeFor(const ct::View& view) const {
  const bool preview = std::max(view.width, view.height) <= options_.preview_max_side;
  return preview && preview_volume_ ? *preview_volume_ : volume_;
}

CtViewProvider::~CtViewProvider() {
  if (preset_thread_.joinable()) preset_thread_.join();
}

void CtViewProvider::StartPresetRendering() {
  if (preset_thread_.joinable()) return;
  preset_thread_ = std::thread([this] {
    const auto start = std::chrono::steady_clock::now();
    for (size_t i = 0; i < views_.size(); ++i) {
      auto jpeg = ViewImageJpeg(views_[i].id);
      if (!jpeg.ok()) {
        spdlog::error("C-arm view '{}': {}", views_[i].id, jpeg.error().message);
        continue;
      }
      spdlog::info("C-arm views: rendered {} ({}/{})", views_[i].label, i + 1, views_.size());
    }
    spdlog::info("C-arm views: {} presets ready in {:.0f} ms", views_.size(), core::MsSince(start));
  });
}

void CtViewProvider::WaitForPresets() {
  if (preset_thread_.joinable()) preset_thread_.join();
}

std::vector<ViewInfo> CtViewProvider::Views() const {
  const core::RigidTransform ct_from_world = this->ct_from_world();
  std::vector<ViewInfo> out;
  for (const auto& v : views_) {
    out.push_back({v.id, v.label, v.orbital_deg, v.angular_deg, v.width, v.height,
                   ct::PWorld(v, ct_from_world)});
  }
  return out;
}

ct::DrrOptions CtViewProvider::DrrFor(const ct::View& view) const {
  ct::DrrOptions drr = options_.drr;
  if (std::max(view.width, view.height) <= options_.preview_max_side) {
    drr.ray_pitch_px = std::max(ct::RayPitchPx(volume_, view, drr), options_.preview_ray_pitch_px);
  }
  return drr;
}

namespace {

bool SameView(const ct::View& a, const ct::View& b) {
  return a.orbital_deg == b.orbital_deg && a.angular_deg == b.angular_deg && a.width == b.width &&
         a.height == b.height;
}

}  // namespace

std::shared_ptr<const ct::ViewIntegrals> CtViewProvider::Integrals(const ct::View& view) const {
  {
    std::lock_guard lock(mutex_);
    for (auto it = integral_cache_.begin(); it != integral_cache_.end(); ++it) {
      if (!SameView((*it)->view, view)) continue;
      integral_cache_.splice(integral_cache_.begin(), integral_cache_, it);  // most recent
      return integral_cache_.front();
    }
  }
  // Rendered outside the lock (as RenderView): the same view rendered twice
  // gives the same integrals.
  // Previews (small views) cast coarser rays (DrrFor) through the coarser
  // copy of the CT (VolumeFor).
  const int pitch = ct::RayPitchPx(volume_, view, DrrFor(view));
  auto kept = std::make_shared<const ct::ViewIntegrals>(ct::KeepIntegrals(
      view, renderer_.LineIntegralsAtPitch(VolumeFor(view), view, options_.drr, pitch),
      options_.drr));
  integral_renders_.fetch_add(1, std::memory_order_relaxed);
  const auto bytes = [](const ct::ViewIntegrals& v) {
    return v.line_integrals.pixels.size() * sizeof(float) + v.image.pixels.size();
  };
  std::lock_guard lock(mutex_);
  integral_cache_.push_front(kept);
  size_t total = 0;
  for (auto it = integral_cache_.begin(); it != integral_cache_.end(); ++it) {
    total += bytes(**it);
    if (total <= options_.integral_cache_bytes || it == integral_cache_.begin()) continue;
    integral_cache_.erase(it, integral_cache_.end());
    break;
  }
  return kept;
}

core::Result<std::string> CtViewProvider::RenderView(const ct::View& view) const {
  // The image is the kept integrals' own (the same as renderer_.Render), so
  // a later shot of this view renders nothing.
  const auto kept = Integrals(view);
  if (!kept->image.pixels.empty()) return ct::EncodeJpeg(kept->image, options_.jpeg_quality);
  return ct::EncodeJpeg(ct::ToFluoroscopy(kept->line_integrals, options_.drr),
                        options_.jpeg_quality);
}

core::Result<std::vector<ct::MetalCylinder>> CtViewProvider::Cylinders(
    const std::vector<ShotTool>& tools) const {
  const core::RigidTransform ct_from_world = this->ct_from_world();
  std::vector<ct::MetalCylinder> cylinders;
  for (const auto& tool : tools) {
    auto mu = ct::MaterialMuPerMm(tool.material.empty() ? "steel" : tool.material);
    if (!mu.ok()) return core::Fail("tool '" + tool.name + "': " + mu.error().message);
    ct::MetalCylinder c{ct_from_world * tool.tip, (ct_from_world.rotation * tool.axis).normalized(),
                        tool.length_mm, tool.diameter_mm, *mu};
    if (auto valid = c.Validate(); !valid.ok()) {
      return core::Fail("tool '" + tool.name + "': " + valid.error().message);
    }
    cylinders.push_back(c);
  }
  return cylinders;
}

core::Result<std::string> CtViewProvider::ShotJpeg(const ShotRequest& request,
                                                   const std::vector<ShotTool>& tools) const {
  std::optional<ct::View> view;
  if (!request.view_id.empty()) {
    for (const auto& v : views_) {
      if (v.id == request.view_id) view = v;
    }
    if (!view) return core::NotFound("no C-arm view '" + request.view_id + "'");
  } else {
    auto requested = RequestedView(request.render);
    if (!requested.ok()) return requested.error();
    view = std::move(requested).value();
  }
  auto cylinders = Cylinders(tools);
  if (!cylinders.ok()) return cylinders.error();
  const auto kept = Integrals(*view);
  return ct::EncodeJpeg(
      ct::CompositeFluoroscopy(*kept, *cylinders, options_.composite, options_.drr),
      options_.jpeg_quality);
}

core::Result<std::string> CtViewProvider::ViewImageJpeg(const std::string& id) const {
  {
    std::lock_guard lock(mutex_);
    if (auto it = jpeg_cache_.find(id); it != jpeg_cache_.end()) return it->second;
  }
  for (const auto& v : views_) {
    if (v.id != id) continue;
    // Rendered outside the lock: two requests may both render, and the
    // result is the same image.
    auto jpeg = RenderView(v);
    if (!jpeg.ok()) return jpeg.error();
    std::lock_guard lock(mutex_);
    jpeg_cache_[id] = *jpeg;
    return jpeg;
  }
  return core::Fail("no C-arm view '" + id + "'");
}

double CtViewProvider::RoundRenderAngle(double angle_deg) const {
  return std::round(angle_deg / options_.render_step_deg) * options_.render_step_deg;
}

core::Result<ct::View> CtViewProvider::RequestedView(const RenderRequest& request) const {
  if (!std::isfinite(request.orbital_deg) || std::abs(request.orbital_deg) > 180.0) {
    return core::Fail("orbital angle must be within [-180, 180] degrees");
  }
  if (!std::isfinite(request.angular_deg) || std::abs(request.angular_deg) > 90.0) {
    return core::Fail("angular angle must be within [-90, 90] degrees");
  }
  const int width = request.width ? request.width : options_.width;
  const int height = request.height ? request.height : options_.height;
  if (width < 16 || width > 4096 || height < 16 || height > 4096) {
    return core::Fail("view size must be 16..4096 pixels, got " + std::to_string(width) + "x" +
                      std::to_string(height));
  }
  // Rounded as the render cache keys them, so render.json's P and the
  // (possibly cached) render.jpg always describe the same view.
  ct::ViewSpec spec{"custom", "custom", RoundRenderAngle(request.orbital_deg),
                    RoundRenderAngle(request.angular_deg)};
  return ct::MakeView(options_.geometry, spec, isocentre_mm_, width, height);
}

core::Result<std::string> CtViewProvider::RenderJpeg(double orbital_deg, double angular_deg) const {
  return RenderSizedJpeg({orbital_deg, angular_deg, 0, 0});
}

core::Result<std::string> CtViewProvider::RenderSizedJpeg(const RenderRequest& request) const {
  auto view = RequestedView(request);
  if (!view.ok()) return view.error();
  const auto same = [&](const Rendered& r) {
    return r.orbital_deg == view->orbital_deg && r.angular_deg == view->angular_deg &&
           r.width == view->width && r.height == view->height;
  };
  {
    std::lock_guard lock(mutex_);
    for (auto it = render_cache_.begin(); it != render_cache_.end(); ++it) {
      if (!same(*it)) continue;
      render_cache_.splice(render_cache_.begin(), render_cache_, it);  // most recent
      return render_cache_.front().jpeg;
    }
  }
  auto jpeg = RenderView(*view);
  if (!jpeg.ok()) return jpeg;
  renders_.fetch_add(1, std::memory_order_relaxed);
  std::lock_guard lock(mutex_);
  render_cache_.push_front(
      {view->orbital_deg, view->angular_deg, view->width, view->height, *jpeg});
  if (render_cache_.size() > options_.render_cache_entries) render_cache_.pop_back();
  return jpeg;
}

core::Result<ViewInfo> CtViewProvider::RenderInfo(const RenderRequest& request) const {
  auto view = RequestedView(request);
  if (!view.ok()) return view.error();
  // The same View the JPEG is rendered from, so P and pixels agree exactly.
  return ViewInfo{view->id,
                  view->label,
                  view->orbital_deg,
                  view->angular_deg,
                  view->width,
                  view->height,
                  ct::PWorld(*view, ct_from_world())};
}

void CtViewProvider::SetCtFromWorld(const core::RigidTransform& ct_from_world) {
  std::lock_guard lock(mutex_);
  ct_from_world_ = ct_from_world;
}

core::RigidTransform CtViewProvider::ct_from_world() const {
  std::lock_guard lock(mutex_);
  return ct_from_world_;
}

}  // namespace station::server::views
