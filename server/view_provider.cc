// REST routes of the C-arm views.
#include "server/view_provider.h"

#include <cmath>
#include <cstdlib>

namespace station::server {

using net::ErrorResponse;
using net::HttpRequest;
using net::HttpResponse;
using net::JsonResponse;
using net::Router;
namespace {

bool ParseAngle(const HttpRequest& r, const std::string& key, double* out) {
  auto it = r.query.find(key);
  if (it == r.query.end()) {
    *out = 0;
    return true;
  }
  char* end = nullptr;
  const double v = std::strtod(it->second.c_str(), &end);
  if (it->second.empty() || *end != '\0' || !std::isfinite(v) || std::abs(v) > 180) return false;
  *out = v;
  return true;
}

HttpResponse Jpeg(std::string bytes) {
  HttpResponse r;
  r.content_type = "image/jpeg";
  r.body = std::move(bytes);
  return r;
}

}  // namespace

void RegisterViewRoutes(Router& router, std::shared_ptr<const ViewProvider> provider,
                        std::function<void(std::function<void(bool)>)> render_queue) {
  router.Add("GET", "/api/views", [provider](const HttpRequest&) {
    nlohmann::json views = nlohmann::json::array();
    for (const auto& v : provider->Views()) {
      nlohmann::json P = nlohmann::json::array();
      for (int i = 0; i < 3; ++i) P.push_back({v.P(i, 0), v.P(i, 1), v.P(i, 2), v.P(i, 3)});
      views.push_back({{"id", v.id},
                       {"label", v.label},
                       {"angles", {{"orbital", v.orbital_deg}, {"angular", v.angular_deg}}},
                       {"width", v.width},
                       {"height", v.height},
                       {"P", P}});
    }
    return JsonResponse(views);
  });
  // Registered before the {id} pattern so "render.jpg" is never taken for an id
  // (it has two segments, the {id} route three, but the order documents it).
  router.Add(
      "GET", "/api/views/render.jpg",
      [provider](const HttpRequest& r) {
        double orbital = 0, angular = 0;
        if (!ParseAngle(r, "orbital", &orbital) || !ParseAngle(r, "angular", &angular)) {
          return ErrorResponse(
              core::Fail("orbital and angular must be numbers in [-180, 180] degrees"));
        }
        auto jpeg = provider->RenderJpeg(orbital, angular);
        // 422: numbers the request parsed but the C-arm cannot take (e.g. an
        // angular angle past 90 degrees): kept apart from 400, which is for
        // a query that does not parse.
        if (!jpeg.ok()) return ErrorResponse(422, jpeg.error().message);
        return Jpeg(std::move(jpeg).value());
      },
      net::RouteOptions{.blocking = true, .queue = std::move(render_queue)});
  router.Add(
      "GET", "/api/views/{id}/image.jpg",
      [provider](const HttpRequest& r) {
        auto jpeg = provider->ViewImageJpeg(r.params.at("id"));
        if (!jpeg.ok()) return ErrorResponse(core::NotFound(jpeg.error().message));
        return Jpeg(std::move(jpeg).value());
      },
      net::RouteOptions{.blocking = true});
}

}  // namespace station::server
