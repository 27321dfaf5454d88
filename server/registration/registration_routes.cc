// Registration routes: thin HTTP mapping around RegistrationService.
#include "server/registration/registration_routes.h"

#include <charconv>

#include "core/files.h"
#include "core/json_doc.h"
#include "core/registration.h"
#include "server/sessions/session_routes.h"

namespace station::server::registration {

using server::net::ErrorResponse;
using server::net::HttpRequest;
using server::net::HttpResponse;
using server::net::JsonResponse;
using sessions::Instructor;
using sessions::WithAuth;

namespace {

HttpResponse CaptureRoute(RegistrationService& service, const HttpRequest& request,
                          int64_t now_us) {
  const std::string& text = request.params.at("id");
  int id = 0;
  const auto r = std::from_chars(text.data(), text.data() + text.size(), id);
  if (r.ec != std::errc() || r.ptr != text.data() + text.size()) {
    return ErrorResponse(core::Fail("bad fiducial id \"" + text + "\": expected an integer"));
  }
  // Unknown fiducial: 404; probe unseen or moving: 409.
  auto capture = service.CaptureFiducial(id, now_us);
  if (!capture.ok()) return ErrorResponse(capture.error());
  return JsonResponse({{"id", capture->id},
                       {"world", core::ToJson(capture->world)},
                       {"spread_mm", capture->spread_mm},
                       {"samples", capture->samples}});
}

HttpResponse SolveRoute(RegistrationService& service) {
  auto solved = service.Solve();
  // 422, not 400: the request is fine, the captured points are not (too few,
  // collinear). No ErrorCode says that, so the status is stated here.
  if (!solved.ok()) return ErrorResponse(422, solved.error().message);
  const core::Registration& reg = solved->registration;
  nlohmann::json out = core::RegistrationToJson(reg);
  // Predicted TRE at the fiducials' centroid (extension; CT frame).
  std::vector<Eigen::Vector3d> ct;
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  for (const auto& p : reg.points) {
    ct.push_back(p.ct);
    centroid += p.ct;
  }
  centroid /= static_cast<double>(ct.size());
  out["predicted_tre_mm"] =
      core::PredictedTreMm(ct, core::EstimateFleFromFre(reg.fre_mm, ct.size()), centroid);
  return JsonResponse(out);
}

}  // namespace

void AddRegistrationRoutes(server::net::Router& router, sessions::Accounts& accounts,
                           RegistrationService& service, std::function<int64_t()> clock) {
  const server::net::RouteOptions kAuth{.blocking = true};  // authentication reads the database
  router.Add("GET", "/api/registration",
             WithAuth(accounts,
                      [&service](const HttpRequest&, const Instructor&) {
                        return JsonResponse(service.StatusJson());
                      }),
             kAuth);
  router.Add("POST", "/api/registration/fiducials/{id}",
             WithAuth(accounts,
                      [&service, clock](const HttpRequest& r, const Instructor&) {
                        return CaptureRoute(service, r, clock());
                      }),
             kAuth);
  router.Add("DELETE", "/api/registration/fiducials",
             WithAuth(accounts,
                      [&service](const HttpRequest&, const Instructor&) {
                        service.ClearCaptures();
                        return JsonResponse(service.StatusJson());
                      }),
             kAuth);
  router.Add("POST", "/api/registration/solve",
             WithAuth(accounts, [&service](const HttpRequest&,
                                           const Instructor&) { return SolveRoute(service); }),
             kAuth);
}

}  // namespace station::server::registration
