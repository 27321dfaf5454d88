// The seam for C-arm views (spec section 3, /api/views): the ct module
// implements ViewProvider; RegisterViewRoutes puts its routes on the router.
// A server without a provider simply has no /api/views routes.
#pragma once

#include <Eigen/Core>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "core/camera.h"
#include "core/result.h"
#include "server/net/router.h"

namespace station::server {

struct ViewInfo {
  std::string id;          // "ap"
  std::string label;       // "AP"
  double orbital_deg = 0;  // DICOM: LAO positive
  double angular_deg = 0;  // DICOM: cranial positive
  int width = 0;
  int height = 0;
  core::Matrix34d P = core::Matrix34d::Zero();  // world homogeneous -> view pixels
};

// A C-arm position and image size for GET /api/views/render.{jpg,json};
// width / height 0: the provider's default size.
struct RenderRequest {
  double orbital_deg = 0;
  double angular_deg = 0;
  int width = 0;
  int height = 0;
};

// A tool as a fluoroscopy shot shows it: its shaft (spec section 6) in the
// tracking world, mm, from the tip along `axis` (unit).
struct ShotTool {
  std::string name;
  Eigen::Vector3d tip = Eigen::Vector3d::Zero();
  Eigen::Vector3d axis = Eigen::Vector3d::UnitY();
  double length_mm = 0;
  double diameter_mm = 0;
  std::string material;  // "" : steel
};

// The view of a shot: a preset by id, else `render` (as render.jpg).
struct ShotRequest {
  std::string view_id;
  RenderRequest render;
};

// Thread-safe: called from the HTTP worker pool concurrently.
class ViewProvider {
 public:
  virtual ~ViewProvider() = default;
  virtual std::vector<ViewInfo> Views() const = 0;
  // JPEG bytes of a preset view; an error names the unknown id (-> 404).
  virtual core::Result<std::string> ViewImageJpeg(const std::string& id) const = 0;
  // JPEG of a view at any angle (may take tens of ms; runs on the worker pool).
  virtual core::Result<std::string> RenderJpeg(double orbital_deg, double angular_deg) const = 0;
  // The view of a request without its image (fast, no rendering): id
  // "custom", its size, and P in the tracking world for pixels of the image
  // RenderSizedJpeg gives for the same request. Error: angles or size the
  // C-arm cannot take. The default: the provider has no projection to give.
  virtual core::Result<ViewInfo> RenderInfo(const RenderRequest& request) const;
  // JPEG of a request. The default takes only the default size (RenderJpeg).
  virtual core::Result<std::string> RenderSizedJpeg(const RenderRequest& request) const;
  // JPEG of a fluoroscopy shot with `tools` in the image (realistic mode:
  // metal composited into the view's line integrals). NotFound: unknown
  // view id; other errors: angles, size or a tool the C-arm cannot take.
  // The default: this C-arm takes no shots.
  virtual core::Result<std::string> ShotJpeg(const ShotRequest& request,
                                             const std::vector<ShotTool>& tools) const;
};

// GET /api/views, GET /api/views/{id}/image.jpg, GET /api/views/render.jpg
// and GET /api/views/render.json (spec section 6: P of the render.jpg its
// "image" names; both take orbital, angular, width and height).
// `render_queue` (RouteOptions::queue): where render.jpg runs, answering 429
// when full; empty: on the worker pool.
void RegisterViewRoutes(net::Router& router, std::shared_ptr<const ViewProvider> provider,
                        std::function<void(std::function<void(bool)>)> render_queue = {});

// GET /api/views/shot.jpg?view=ID or ?orbital=A&angular=B[&width=W&height=H]
// (public): the view as a fluoroscopy shot now, the tools `tools_now` gives
// (the tracked ones) composited in as metal. Runs on the worker pool.
using ShotToolsSource = std::function<std::vector<ShotTool>()>;
void RegisterShotRoute(net::Router& router, std::shared_ptr<const ViewProvider> provider,
                       ShotToolsSource tools_now);

}  // namespace station::server
