// REST routes of the C-arm views.
#include "server/view_provider.h"

#include <charconv>
#include <cmath>
#include <cstdlib>
#include <optional>
#include <string>
#include <system_error>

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

// Largest render side: a 2048^2 DRR is seconds of CPU on the worker pool.
constexpr int kMaxRenderSide = 2048;

// width / height: absent (0, the provider's size) or an integer 16..2048.
bool ParseSide(const HttpRequest& r, const std::string& key, int* out) {
  auto it = r.query.find(key);
  *out = 0;
  if (it == r.query.end()) return true;
  const std::string& text = it->second;
  int v = 0;
  const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), v);
  if (ec != std::errc() || end != text.data() + text.size() || v < 16 || v > kMaxRenderSide)
    return false;
  *out = v;
  return true;
}

// The request of render.jpg / render.json, or nullopt (400).
std::optional<RenderRequest> ParseRenderRequest(const HttpRequest& r) {
  RenderRequest q;
  if (!ParseAngle(r, "orbital", &q.orbital_deg) || !ParseAngle(r, "angular", &q.angular_deg) ||
      !ParseSide(r, "width", &q.width) || !ParseSide(r, "height", &q.height))
    return std::nullopt;
  return q;
}

const char* kRenderQueryError =
    "orbital and angular must be numbers in [-180, 180] degrees, width and height integers in "
    "[16, 2048] pixels";

// Shortest text that reads back as the same double (std::to_chars).
std::string Shortest(double v) {
  char buf[64];
  const auto [end, ec] = std::to_chars(buf, buf + sizeof buf, v);
  return ec == std::errc() ? std::string(buf, end) : std::to_string(v);
}

nlohmann::json MatrixJson(const core::Matrix34d& P) {
  nlohmann::json rows = nlohmann::json::array();
  for (int i = 0; i < 3; ++i) rows.push_back({P(i, 0), P(i, 1), P(i, 2), P(i, 3)});
  return rows;
}

HttpResponse Jpeg(std::string bytes) {
  HttpResponse r;
  r.content_type = "image/jpeg";
  r.body = std::move(bytes);
  return r;
}

}  // namespace

core::Result<ViewInfo> ViewProvider::RenderInfo(const RenderRequest&) const {
  return core::Fail("this C-arm gives no projection for other angles");
}

core::Result<std::string> ViewProvider::RenderSizedJpeg(const RenderRequest& request) const {
  if (request.width || request.height) return core::Fail("this C-arm renders one size only");
  return RenderJpeg(request.orbital_deg, request.angular_deg);
}

core::Result<std::string> ViewProvider::ShotJpeg(const ShotRequest&,
                                                 const std::vector<ShotTool>&) const {
  return core::Fail("this C-arm takes no shots with tools");
}

void RegisterShotRoute(Router& router, std::shared_ptr<const ViewProvider> provider,
                       ShotToolsSource tools_now) {
  router.Add(
      "GET", "/api/views/shot.jpg",
      [provider, tools_now = std::move(tools_now)](const HttpRequest& r) {
        ShotRequest shot;
        if (auto it = r.query.find("view"); it != r.query.end()) {
          shot.view_id = it->second;
          if (shot.view_id.empty()) return ErrorResponse(core::Fail("view must name a view"));
        } else {
          const auto request = ParseRenderRequest(r);
          if (!request) return ErrorResponse(core::Fail(kRenderQueryError));
          shot.render = *request;
        }
        auto jpeg = provider->ShotJpeg(shot, tools_now ? tools_now() : std::vector<ShotTool>{});
        if (!jpeg.ok()) {
          if (jpeg.error().code == core::ErrorCode::kNotFound) return ErrorResponse(jpeg.error());
          return ErrorResponse(422, jpeg.error().message);
        }
        HttpResponse response = Jpeg(std::move(jpeg).value());
        response.headers.emplace_back("Cache-Control", "no-store");  // each shot is new
        return response;
      },
      net::RouteOptions{.blocking = true});
}

void RegisterViewRoutes(Router& router, std::shared_ptr<const ViewProvider> provider,
                        std::function<void(std::function<void(bool)>)> render_queue) {
  router.Add("GET", "/api/views", [provider](const HttpRequest&) {
    nlohmann::json views = nlohmann::json::array();
    for (const auto& v : provider->Views()) {
      const nlohmann::json P = MatrixJson(v.P);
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
        const auto request = ParseRenderRequest(r);
        if (!request) return ErrorResponse(core::Fail(kRenderQueryError));
        auto jpeg = provider->RenderSizedJpeg(*request);
        // 422: numbers the request parsed but the C-arm cannot take (e.g. an
        // angular angle past 90 degrees): kept apart from 400, which is for
        // a query that does not parse.
        if (!jpeg.ok()) return ErrorResponse(422, jpeg.error().message);
        return Jpeg(std::move(jpeg).value());
      },
      net::RouteOptions{.blocking = true, .queue = std::move(render_queue)});
  // P only: no rendering, so not blocking; the image is fetched from "image".
  router.Add("GET", "/api/views/render.json", [provider](const HttpRequest& r) {
    const auto request = ParseRenderRequest(r);
    if (!request) return ErrorResponse(core::Fail(kRenderQueryError));
    auto view = provider->RenderInfo(*request);
    if (!view.ok()) return ErrorResponse(422, view.error().message);
    const std::string image = "/api/views/render.jpg?orbital=" + Shortest(view->orbital_deg) +
                              "&angular=" + Shortest(view->angular_deg) +
                              "&width=" + std::to_string(view->width) +
                              "&height=" + std::to_string(view->height);
    return JsonResponse(
        {{"angles", {{"orbital", view->orbital_deg}, {"angular", view->angular_deg}}},
         {"width", view->width},
         {"height", view->height},
         {"P", MatrixJson(view->P)},
         {"image", image}});
  });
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
