// Ray-cast rendering of spheres through the distorted camera model.
#include "pi-agent/synthetic_scene.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <functional>
#include <opencv2/imgproc.hpp>
#include <optional>
#include <random>
#include <string>

namespace station::agent {
namespace {

constexpr int kNoiseMargin = 64;

struct CameraSphere {
  const Sphere* sphere;
  Eigen::Vector3d centre;  // camera frame
  cv::Rect bbox;
  int truth_index = -1;
};

// Nearest hit of the unit ray d (from the camera centre) with a sphere;
// returns the ray parameter or -1. |d| = 1, so t^2 - 2 t (d.c) + |c|^2 - R^2 = 0.
double Intersect(const Eigen::Vector3d& d, const Eigen::Vector3d& c, double radius) {
  const double b = d.dot(c);
  const double disc = b * b - c.squaredNorm() + radius * radius;
  if (disc < 0) return -1;
  const double t = b - std::sqrt(disc);
  return t > 0 ? t : -1;
}

// Clutter: dim or unsaturated shapes (cables, cloth folds, a hand in shadow).
void DrawClutter(int count, std::mt19937_64& rng, cv::Mat& background) {
  const int w = background.cols, h = background.rows;
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  const double scale = w / 640.0;
  for (int i = 0; i < count; ++i) {
    const cv::Point p(static_cast<int>(uni(rng) * w), static_cast<int>(uni(rng) * h));
    const bool grey = uni(rng) < 0.5;
    const double level = grey ? 40 + 80 * uni(rng) : 20 + 20 * uni(rng);
    cv::Scalar colour = grey ? cv::Scalar(level, level * 0.95, level * 1.05)
                             : cv::Scalar(level * uni(rng), level * uni(rng), level * uni(rng));
    const int kind = static_cast<int>(uni(rng) * 3);
    const int size = static_cast<int>((10 + 60 * uni(rng)) * scale);
    if (kind == 0) {
      cv::rectangle(background, p, p + cv::Point(size, size / 2), colour, cv::FILLED, cv::LINE_AA);
    } else if (kind == 1) {
      cv::line(background, p, p + cv::Point(size * 2, size / 3), colour, std::max(1, size / 8),
               cv::LINE_AA);
    } else {
      cv::circle(background, p, size / 2, colour, cv::FILLED, cv::LINE_AA);
    }
  }
}

// Decoys: saturated marker hues in shapes no sphere makes (bars, rings,
// crosses, squares), to test that shape filters reject them.
void DrawDecoys(int count, std::mt19937_64& rng, cv::Mat& background) {
  const int w = background.cols, h = background.rows;
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  const double scale = w / 640.0;
  for (int i = 0; i < count; ++i) {
    const int id = 1 + i % 4;
    const cv::Vec3b c = MarkerColour(id);
    const cv::Scalar colour(c[0], c[1], c[2]);
    const cv::Point p(static_cast<int>((0.1 + 0.8 * uni(rng)) * w),
                      static_cast<int>((0.1 + 0.8 * uni(rng)) * h));
    const int size = static_cast<int>((12 + 14 * uni(rng)) * scale);
    switch ((i / 4) % 4) {
      case 0: {  // a bar at a random angle
        const double a = uni(rng) * CV_PI;
        const cv::Point d(static_cast<int>(2 * size * std::cos(a)),
                          static_cast<int>(2 * size * std::sin(a)));
        cv::line(background, p - d, p + d, colour, std::max(3, size / 3), cv::LINE_AA);
        break;
      }
      case 1:  // a ring
        cv::circle(background, p, size, colour, std::max(2, size / 4), cv::LINE_AA);
        break;
      case 2:  // a cross
        cv::line(background, p - cv::Point(size, 0), p + cv::Point(size, 0), colour,
                 std::max(3, size / 3), cv::LINE_AA);
        cv::line(background, p - cv::Point(0, size), p + cv::Point(0, size), colour,
                 std::max(3, size / 3), cv::LINE_AA);
        break;
      default: {  // a rotated square
        const cv::RotatedRect r(
            p, cv::Size2f(static_cast<float>(1.6 * size), static_cast<float>(1.6 * size)),
            static_cast<float>(uni(rng) * 90));
        cv::Point2f v[4];
        r.points(v);
        std::vector<cv::Point> poly(v, v + 4);
        cv::fillConvexPoly(background, poly, colour, cv::LINE_AA);
        break;
      }
    }
  }
}

// A colour of marker `id`'s default hue range, saturated, at value v.
cv::Scalar MarkerHueAt(int id, double v, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  // Hue centres inside DefaultMarkerConfig() (OpenCV units) and a spread
  // that stays inside each range.
  static constexpr double kHue[4] = {62, 29, 115, 178}, kSpread[4] = {12, 6, 10, 4};
  const int k = (id - 1) % 4;
  double h = kHue[k] + kSpread[k] * (2 * uni(rng) - 1);
  if (h >= 180) h -= 180;
  cv::Mat hsv(1, 1, CV_8UC3, cv::Scalar(h, 170 + 85 * uni(rng), v)), bgr;
  cv::cvtColor(hsv, bgr, cv::COLOR_HSV2BGR);
  const cv::Vec3b c = bgr.at<cv::Vec3b>(0, 0);
  return cv::Scalar(c[0], c[1], c[2]);
}

// Rectangles of marker colours, too dark to be a lit marker (V 50-70) but
// inside the default ranges: every one passes the colour test.
void DrawClutterRects(int count, std::mt19937_64& rng, cv::Mat& background) {
  const int w = background.cols, h = background.rows;
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  for (int i = 0; i < count; ++i) {
    const cv::Scalar colour = MarkerHueAt(1 + i % 4, 50 + 20 * uni(rng), rng);
    const cv::Point2f centre(static_cast<float>(uni(rng) * w), static_cast<float>(uni(rng) * h));
    const cv::Size2f size(static_cast<float>((0.08 + 0.17 * uni(rng)) * w),
                          static_cast<float>((0.05 + 0.12 * uni(rng)) * w));
    const cv::RotatedRect r(centre, size, static_cast<float>(uni(rng) * 180));
    cv::Point2f v[4];
    r.points(v);
    std::vector<cv::Point> poly(v, v + 4);
    cv::fillConvexPoly(background, poly, colour, cv::LINE_AA);
  }
}

// The photograph scaled to cover w x h and centre-cropped.
cv::Mat CoverWithPhoto(const cv::Mat& photo, int w, int h) {
  const double scale =
      std::max(static_cast<double>(w) / photo.cols, static_cast<double>(h) / photo.rows);
  cv::Mat scaled;
  cv::resize(photo, scaled,
             cv::Size(std::max(w, static_cast<int>(std::ceil(photo.cols * scale))),
                      std::max(h, static_cast<int>(std::ceil(photo.rows * scale)))),
             0, 0, scale > 1 ? cv::INTER_CUBIC : cv::INTER_AREA);
  return scaled(cv::Rect((scaled.cols - w) / 2, (scaled.rows - h) / 2, w, h)).clone();
}

// The shaft runs along the tool's y axis from the tip, in the marker
// plane's back (z = 0); drawn first so the markers cover it.
void DrawShaft(const core::Camera& camera, const core::RigidTransform& world_from_tool,
               double light_gain, cv::Mat& img) {
  const double f = camera.intrinsics().K(0, 0);
  const auto a = camera.Project(world_from_tool * Eigen::Vector3d(0, 0, 0));
  const auto b = camera.Project(world_from_tool * Eigen::Vector3d(0, 270, 0));
  const Eigen::Vector3d mid =
      camera.camera_from_world() * (world_from_tool * Eigen::Vector3d(0, 135, 0));
  if (a && b && mid.z() > 1) {
    const int thick = std::max(1, static_cast<int>(std::lround(f * 4.0 / mid.z())));
    const double g = 60 * light_gain;
    cv::line(img, cv::Point(cvRound(a->x()), cvRound(a->y())),
             cv::Point(cvRound(b->x()), cvRound(b->y())), cv::Scalar(g, g, g * 1.05), thick,
             cv::LINE_AA);
  }
}

// Moves a sphere's centre (camera frame) at its depth so that its
// projection moves by `shift_px`; unchanged if that pixel cannot be undistorted.
Eigen::Vector3d ShiftImage(const core::Camera& camera, const Eigen::Vector3d& centre,
                           const Eigen::Vector2d& projection, const Eigen::Vector2d& shift_px) {
  auto n = camera.intrinsics().UndistortToNormalised(projection + shift_px);
  if (!n.ok()) return centre;
  return Eigen::Vector3d(n->x(), n->y(), 1.0) * centre.z();
}

// The spheres in front of the camera with their pixel boxes (clipped to the
// image); a truth entry per marker sphere when `truth` is given. `shifts_px`
// (empty, or one per sphere) moves each marker sphere's image (the truth
// keeps the unmoved projection).
std::vector<CameraSphere> PlaceSpheres(const core::Camera& camera,
                                       const std::vector<Sphere>& spheres,
                                       const std::vector<Eigen::Vector2d>& shifts_px,
                                       std::vector<MarkerTruth>* truth) {
  const double f = camera.intrinsics().K(0, 0);
  std::vector<CameraSphere> cams;
  if (truth) truth->clear();
  const cv::Rect image(0, 0, camera.width(), camera.height());
  for (size_t i = 0; i < spheres.size(); ++i) {
    const Sphere& s = spheres[i];
    CameraSphere cs{&s, camera.camera_from_world() * s.centre_in_world, {}, -1};
    const double dist = cs.centre.norm();
    if (cs.centre.z() <= s.radius_mm || dist <= s.radius_mm * 1.01) continue;
    const auto true_c = camera.Project(s.centre_in_world);
    if (!true_c) continue;
    std::optional<Eigen::Vector2d> c = true_c;
    if (!shifts_px.empty() && s.id != 0) {
      cs.centre = ShiftImage(camera, cs.centre, *true_c, shifts_px[i]);
      c = camera.intrinsics().ProjectFromCamera(cs.centre);
      if (!c) continue;
    }
    // Angular radius asin(R/|c|), mapped to pixels with margin for the
    // off-axis stretch and the local distortion scale.
    const double r_px = f * std::tan(std::asin(s.radius_mm / dist)) * 1.6 + 4;
    cs.bbox = cv::Rect(cv::Point(static_cast<int>(std::floor(c->x() - r_px)),
                                 static_cast<int>(std::floor(c->y() - r_px))),
                       cv::Point(static_cast<int>(std::ceil(c->x() + r_px)) + 1,
                                 static_cast<int>(std::ceil(c->y() + r_px)) + 1));
    if (truth && s.id != 0) {
      cs.truth_index = static_cast<int>(truth->size());
      MarkerTruth t;
      t.id = s.id;
      t.centre_projection = *true_c;
      t.in_image = (cs.bbox & image) == cs.bbox;
      truth->push_back(t);
    }
    cs.bbox &= image;
    cams.push_back(cs);
  }
  return cams;
}

// Per truth marker: area of its whole and of its visible silhouette and the
// silhouette's coordinate sums, in (sub)pixels.
struct TruthSums {
  explicit TruthSums(size_t n) : full_area(n, 0), vis_area(n, 0), sum_u(n, 0), sum_v(n, 0) {}
  std::vector<double> full_area, vis_area, sum_u, sum_v;
};

// What shading the spheres' pixels works on.
struct ShadeState {
  ShadeState(const core::Intrinsics& intrinsics, const SceneOptions& scene_options,
             const std::vector<CameraSphere>& spheres, double gain, size_t truth_count)
      : in(intrinsics),
        options(scene_options),
        cams(spheres),
        f(intrinsics.K(0, 0)),
        light_gain(gain),
        ss(std::max(1, scene_options.supersample)),
        sums(truth_count) {}

  const core::Intrinsics& in;
  const SceneOptions& options;
  const std::vector<CameraSphere>& cams;
  double f;
  double light_gain;
  int ss;  // samples per side of an edge pixel
  // Light from near the camera (a ring light), slightly above and left.
  Eigen::Vector3d to_light = Eigen::Vector3d(-0.25, -0.35, -1.0).normalized();
  TruthSums sums;

  // Ray of a (sub)pixel: undistort to normalised coordinates, normalise.
  bool Ray(double u, double v, Eigen::Vector3d* d) const {
    auto n = in.UndistortToNormalised(Eigen::Vector2d(u, v));
    if (!n.ok()) return false;
    *d = Eigen::Vector3d(n->x(), n->y(), 1.0).normalized();
    return true;
  }
};

// Edge test at the pixel centre: is any sphere's silhouette within ~2
// pixels (angle 2/f) of ray d? If not, one sample decides the pixel.
bool NearSilhouette(const ShadeState& s, const Eigen::Vector3d& d, int x, int y) {
  bool edge = false;
  for (const auto& cs : s.cams) {
    if (!cs.bbox.contains(cv::Point(x, y))) continue;
    const double along = d.dot(cs.centre);
    const double off = std::sqrt(std::max(0.0, cs.centre.squaredNorm() - along * along));
    if (std::abs(off - cs.sphere->radius_mm) < 2.5 * along / s.f) edge = true;
  }
  return edge;
}

// One sample ray ds at sub-pixel (su, sv) of a pixel split n_side x n_side:
// adds to the truth sums and, when a sphere is hit, its shaded colour to
// colour_sum and 1 to covered.
void ShadeSample(ShadeState& s, const Eigen::Vector3d& ds, double su, double sv, int n_side,
                 Eigen::Vector3d& colour_sum, double& covered) {
  double best_t = -1;
  const CameraSphere* best = nullptr;
  for (const auto& cs : s.cams) {
    const double t = Intersect(ds, cs.centre, cs.sphere->radius_mm);
    if (t < 0) continue;
    if (cs.truth_index >= 0) {
      s.sums.full_area[cs.truth_index] += 1.0 / (n_side * n_side);
      s.sums.sum_u[cs.truth_index] += su / (n_side * n_side);
      s.sums.sum_v[cs.truth_index] += sv / (n_side * n_side);
    }
    if (best == nullptr || t < best_t) {
      best_t = t;
      best = &cs;
    }
  }
  if (best == nullptr) return;
  if (best->truth_index >= 0) s.sums.vis_area[best->truth_index] += 1.0 / (n_side * n_side);
  const Eigen::Vector3d normal = (best_t * ds - best->centre) / best->sphere->radius_mm;
  const double shade =
      s.options.ambient + s.options.diffuse * std::max(0.0, normal.dot(s.to_light));
  const cv::Vec3b c = best->sphere->bgr;
  colour_sum += Eigen::Vector3d(c[0], c[1], c[2]) * shade * s.light_gain;
  covered += 1;
}

// Blends the spheres' coverage of pixel (x, y) over px (supersampled near
// a silhouette).
void ShadePixel(ShadeState& s, int x, int y, cv::Vec3b& px) {
  Eigen::Vector3d d;
  if (!s.Ray(x, y, &d)) return;
  const int n_side = NearSilhouette(s, d, x, y) ? s.ss : 1;
  Eigen::Vector3d colour_sum = Eigen::Vector3d::Zero();
  double covered = 0;
  for (int sy = 0; sy < n_side; ++sy) {
    for (int sx = 0; sx < n_side; ++sx) {
      const double su = x + (sx + 0.5) / n_side - 0.5, sv = y + (sy + 0.5) / n_side - 0.5;
      Eigen::Vector3d ds = d;
      if (n_side > 1 && !s.Ray(su, sv, &ds)) continue;
      ShadeSample(s, ds, su, sv, n_side, colour_sum, covered);
    }
  }
  if (covered == 0) return;
  const double alpha = covered / (n_side * n_side);
  const Eigen::Vector3d fg = colour_sum / covered;
  for (int ch = 0; ch < 3; ++ch) {
    px[ch] = cv::saturate_cast<uint8_t>(alpha * fg[ch] + (1 - alpha) * px[ch]);
  }
}

void ShadeSpheres(ShadeState& s, cv::Mat& img) {
  const std::vector<CameraSphere>& cams = s.cams;
  for (size_t k = 0; k < cams.size(); ++k) {
    const cv::Rect& box = cams[k].bbox;
    for (int y = box.y; y < box.y + box.height; ++y) {
      cv::Vec3b* row = img.ptr<cv::Vec3b>(y);
      for (int x = box.x; x < box.x + box.width; ++x) {
        // A pixel is shaded once, by the first sphere whose box holds it;
        // that pass considers every sphere, so overlaps are depth-tested.
        bool owned_earlier = false;
        for (size_t j = 0; j < k && !owned_earlier; ++j)
          owned_earlier = cams[j].bbox.contains(cv::Point(x, y));
        if (!owned_earlier) ShadePixel(s, x, y, row[x]);
      }
    }
  }
}

void FillTruth(const TruthSums& sums, std::vector<MarkerTruth>& truth) {
  for (size_t i = 0; i < truth.size(); ++i) {
    MarkerTruth& t = truth[i];
    const double full = sums.full_area[i];
    t.area_px = full;
    t.radius_px = std::sqrt(full / CV_PI);
    t.visible_fraction = full > 0 ? sums.vis_area[i] / full : 0;
    if (full > 0) {
      t.u = sums.sum_u[i] / full;
      t.v = sums.sum_v[i] / full;
    }
  }
}

}  // namespace

cv::Vec3b MarkerColour(int id) {
  switch (id) {
    case 1:
      return {40, 200, 40};  // green, hue 60
    case 2:
      return {30, 200, 210};  // yellow, hue 28
    case 3:
      return {210, 60, 30};  // blue, hue 115
    case 4:
      return {40, 30, 210};  // red, hue 178
    default:
      return {128, 128, 128};
  }
}

core::Camera DefaultSimCamera(int width, int height) {
  core::Intrinsics in;
  in.width = width;
  in.height = height;
  const double f = 1000.0 * width / 1280.0;
  in.K << f, 0, (width - 1) / 2.0 + 3.5, 0, f, (height - 1) / 2.0 - 2.5, 0, 0, 1;
  in.distortion = {-0.12, 0.05, 0.0005, -0.0003, 0.0};
  return core::Camera::FromModel("left", in, core::RigidTransform::Identity());
}

SceneRenderer::SceneRenderer(core::Camera camera, SceneOptions options)
    : camera_(std::move(camera)), options_(options) {
  STATION_CHECK(camera_.has_model(),
                "the synthetic scene needs a camera with intrinsics (not DLT only)");
  const int w = camera_.width(), h = camera_.height();
  std::mt19937_64 rng(options_.seed);
  // Dark background with a vertical gradient, as the thesis' black-painted
  // rig and cloth (section 4.3).
  if (!options_.photo.empty()) {
    STATION_CHECK(options_.photo.type() == CV_8UC3, "the scene's photo must be 8-bit BGR");
    background_ = CoverWithPhoto(options_.photo, w, h);
  } else {
    background_.create(h, w, CV_8UC3);
    for (int y = 0; y < h; ++y) {
      const auto g = static_cast<uint8_t>(14 + 16.0 * y / std::max(1, h - 1));
      background_.row(y).setTo(cv::Scalar(g + 2, g, g));
    }
  }
  // Clutter first, then decoys, from one random sequence; the rectangles
  // from their own, so adding them leaves the rest of the scene as it was.
  DrawClutter(options_.clutter, rng, background_);
  DrawDecoys(options_.decoys, rng, background_);
  std::mt19937_64 rect_rng(options_.seed * 104729 + 3);
  DrawClutterRects(options_.clutter_rects, rect_rng, background_);
  cv::Mat noise(h + kNoiseMargin, w + kNoiseMargin, CV_16SC3);
  cv::RNG cv_rng(options_.seed * 7919 + 17);
  cv_rng.fill(noise, cv::RNG::NORMAL, cv::Scalar::all(0), cv::Scalar::all(options_.noise_sigma));
  // One of the two parts is zero at each sample, so img + up - down, each
  // step saturating, equals saturate(img + noise).
  noise.convertTo(noise_up_, CV_8UC3);
  cv::Mat negated = -noise;
  negated.convertTo(noise_down_, CV_8UC3);
}

std::vector<Sphere> SceneRenderer::ToolSpheres(const core::ToolDefinition& tool,
                                               const core::RigidTransform& world_from_tool,
                                               double diameter_mm) {
  std::vector<Sphere> spheres;
  for (const auto& [id, p] : tool.markers_in_tool) {
    spheres.push_back({id, world_from_tool * p, diameter_mm / 2.0, MarkerColour(id)});
  }
  return spheres;
}

std::vector<Eigen::Vector2d> SceneRenderer::CentroidShifts(size_t count, int noise_offset_x,
                                                           int noise_offset_y) const {
  std::vector<Eigen::Vector2d> shifts;
  if (options_.centroid_noise_px <= 0) return shifts;
  // Fresh per frame (the noise window's offsets) and per camera (its name),
  // so that two agents of one rig do not draw the same shifts.
  std::seed_seq seq{static_cast<uint32_t>(options_.seed), static_cast<uint32_t>(noise_offset_x),
                    static_cast<uint32_t>(noise_offset_y),
                    static_cast<uint32_t>(std::hash<std::string>{}(camera_.name()))};
  std::mt19937_64 rng(seq);
  std::normal_distribution<double> normal(0.0, options_.centroid_noise_px);
  for (size_t i = 0; i < count; ++i) {
    const double du = normal(rng);
    shifts.emplace_back(du, normal(rng));
  }
  return shifts;
}

cv::Mat SceneRenderer::Render(const std::vector<Sphere>& spheres, double light_gain,
                              int noise_offset_x, int noise_offset_y,
                              std::vector<MarkerTruth>* truth,
                              const core::RigidTransform* world_from_tool) const {
  const int w = camera_.width(), h = camera_.height();
  cv::Mat img;
  background_.convertTo(img, CV_8UC3, light_gain);
  if (options_.draw_shaft && world_from_tool != nullptr) {
    DrawShaft(camera_, *world_from_tool, light_gain, img);
  }
  const std::vector<CameraSphere> cams = PlaceSpheres(
      camera_, spheres, CentroidShifts(spheres.size(), noise_offset_x, noise_offset_y), truth);
  ShadeState state(camera_.intrinsics(), options_, cams, light_gain, truth ? truth->size() : 0);
  ShadeSpheres(state, img);
  if (truth) FillTruth(state.sums, *truth);
  if (options_.noise_sigma > 0) {
    const int ox = ((noise_offset_x % kNoiseMargin) + kNoiseMargin) % kNoiseMargin;
    const int oy = ((noise_offset_y % kNoiseMargin) + kNoiseMargin) % kNoiseMargin;
    const cv::Rect window(ox, oy, w, h);
    cv::add(img, noise_up_(window), img);
    cv::subtract(img, noise_down_(window), img);
  }
  return img;
}

namespace {

core::RigidTransform CameraStage(const core::Camera& camera, double distance_mm) {
  const core::RigidTransform world_from_camera =
      camera.has_model() ? camera.camera_from_world().Inverse() : core::RigidTransform::Identity();
  return world_from_camera *
         core::RigidTransform{Eigen::Matrix3d::Identity(), Eigen::Vector3d(0, 0, distance_mm)};
}

}  // namespace

core::Result<core::RigidTransform> RigStage(const std::vector<core::Camera>& cameras,
                                            double* mean_distance_mm) {
  std::vector<const core::Camera*> rig;
  for (const auto& c : cameras) {
    if (c.has_model()) rig.push_back(&c);
  }
  if (rig.size() < 2)
    return core::Fail("a rig stage needs at least two cameras with intrinsics and pose");
  // Closest point to the lines c_i + t d_i: sum_i (I - d_i d_i^T) (p - c_i) = 0.
  Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero(), mean_dir = Eigen::Vector3d::Zero();
  for (const core::Camera* c : rig) {
    const Eigen::Vector3d centre = c->CentreInWorld();
    const Eigen::Vector3d d = c->camera_from_world().rotation.row(2).transpose().normalized();
    const Eigen::Matrix3d P = Eigen::Matrix3d::Identity() - d * d.transpose();
    A += P;
    b += P * centre;
    mean_dir += d;
  }
  if (std::abs(A.determinant()) < 1e-9 || mean_dir.norm() < 1e-9)
    return core::Fail("the cameras' optical axes are parallel");
  const Eigen::Vector3d origin = A.ldlt().solve(b);
  const Eigen::Vector3d z = mean_dir.normalized();
  Eigen::Vector3d x = rig[0]->camera_from_world().rotation.row(0).transpose();
  x = (x - x.dot(z) * z).normalized();
  const Eigen::Vector3d y = z.cross(x);
  double sum = 0;
  for (const core::Camera* c : rig) sum += (c->CentreInWorld() - origin).norm();
  if (mean_distance_mm) *mean_distance_mm = sum / static_cast<double>(rig.size());
  core::RigidTransform stage;
  stage.rotation.col(0) = x;
  stage.rotation.col(1) = y;
  stage.rotation.col(2) = z;
  stage.translation = origin;
  return stage;
}

ProbePath::ProbePath(const core::Camera& camera, PathKind kind, double distance_mm, uint64_t seed,
                     const core::ToolDefinition& tool)
    : ProbePath(camera, CameraStage(camera, distance_mm), kind, distance_mm, seed, tool) {}

ProbePath::ProbePath(const core::Camera& camera, const core::RigidTransform& world_from_stage,
                     PathKind kind, double distance_mm, uint64_t seed,
                     const core::ToolDefinition& tool)
    : kind_(kind), world_from_stage_(world_from_stage), distance_mm_(distance_mm) {
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  for (const auto& [id, p] : tool.markers_in_tool) sum += p;
  markers_centroid_in_tool_ =
      tool.markers_in_tool.empty() ? sum : Eigen::Vector3d(sum / tool.markers_in_tool.size());
  // Half the field of view at the working distance.
  double fx = 1000, fy = 1000;
  if (camera.has_model()) {
    fx = camera.intrinsics().K(0, 0);
    fy = camera.intrinsics().K(1, 1);
  }
  half_width_mm_ = distance_mm * camera.width() / (2 * fx);
  half_height_mm_ = distance_mm * camera.height() / (2 * fy);
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  for (int i = 0; i < 6; ++i) {
    freq_[i] = 0.05 + 0.2 * uni(rng);
    phase_[i] = 2 * CV_PI * uni(rng);
  }
}

core::RigidTransform ProbePath::WorldFromTool(double t_s) const {
  // Stage axes as a camera's: x right, y down, z forward. At rest the tool's
  // marker plane (normal +z_tool) faces the cameras, its shaft points up.
  Eigen::Matrix3d stage_from_tool_rest;
  stage_from_tool_rest << 1, 0, 0, 0, -1, 0, 0, 0, -1;
  Eigen::Vector3d offset = Eigen::Vector3d::Zero();
  double yaw = 0.15, pitch = -0.1, roll = 0.05;  // radians; a fixed tilt for kStatic
  // The probe spans ~150 mm, so only part of the field is free to move in.
  const double ax = std::max(0.0, 0.5 * half_width_mm_ - 60),
               ay = std::max(0.0, 0.5 * half_height_mm_ - 70);
  const double w = 2 * CV_PI / 8.0;  // one figure of eight per 8 s
  switch (kind_) {
    case PathKind::kFigure8:
      offset = Eigen::Vector3d(ax * std::sin(w * t_s), ay * std::sin(2 * w * t_s),
                               0.08 * distance_mm_ * std::sin(0.5 * w * t_s));
      yaw = 0.35 * std::sin(w * t_s + 0.3);
      pitch = 0.25 * std::sin(0.7 * w * t_s);
      roll = 0.3 * std::sin(0.5 * w * t_s + 1.0);
      break;
    case PathKind::kRandom: {
      const auto s = [&](int i, double amp) {
        return amp * std::sin(2 * CV_PI * freq_[i] * t_s + phase_[i]);
      };
      offset = Eigen::Vector3d(s(0, ax), s(1, ay), s(2, 0.08 * distance_mm_));
      yaw = s(3, 0.35);
      pitch = s(4, 0.25);
      roll = s(5, 0.3);
      break;
    }
    case PathKind::kStatic:
      break;
  }
  const Eigen::Matrix3d wobble = (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitY()) *
                                  Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitX()) *
                                  Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitZ()))
                                     .toRotationMatrix();
  const Eigen::Matrix3d stage_from_tool_r = wobble * stage_from_tool_rest;
  const core::RigidTransform stage_from_tool{
      stage_from_tool_r, offset - stage_from_tool_r * markers_centroid_in_tool_};
  return world_from_stage_ * stage_from_tool;
}

}  // namespace station::agent
