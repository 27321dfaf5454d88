// The seam for C-arm views (spec section 3, /api/views): the ct module
// implements ViewProvider; RegisterViewRoutes puts its routes on the router.
// A server without a provider simply has no /api/views routes.
#pragma once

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
};

// GET /api/views, GET /api/views/{id}/image.jpg, GET /api/views/render.jpg
// and GET /api/views/render.json (spec section 6: P of the render.jpg its
// "image" names; both take orbital, angular, width and height).
// `render_queue` (RouteOptions::queue): where render.jpg runs, answering 429
// when full; empty: on the worker pool.
void RegisterViewRoutes(net::Router& router, std::shared_ptr<const ViewProvider> provider,
                        std::function<void(std::function<void(bool)>)> render_queue = {});

}  // namespace station::server
