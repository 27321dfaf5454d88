// Slicer export routes: thin HTTP mapping around slicer_files.
#include "server/registration/slicer_routes.h"

#include <memory>

#include "server/registration/slicer_files.h"
#include "server/sessions/session_routes.h"

namespace station::server::registration {
namespace {

using server::net::HttpRequest;
using server::net::HttpResponse;
using sessions::Instructor;

HttpResponse Attachment(std::string body, const std::string& type, const std::string& name) {
  HttpResponse r;
  r.content_type = type;
  r.body = std::move(body);
  r.headers.emplace_back("Content-Disposition", "attachment; filename=\"" + name + "\"");
  return r;
}

// One markups file route: `points` read per request, written as .mrk.json
// or .fcsv by the path's extension.
void AddMarkupsRoutes(server::net::Router& router, sessions::Accounts& accounts,
                      const std::string& stem, std::function<std::vector<MarkupPoint>()> points) {
  const server::net::RouteOptions kAuth{.blocking = true};
  router.Add("GET", "/api/registration/" + stem + ".mrk.json",
             sessions::WithAuth(accounts,
                                [points, stem](const HttpRequest&, const Instructor&) {
                                  return Attachment(EncodeMarkupsJson(points(), stem),
                                                    "application/json", stem + ".mrk.json");
                                }),
             kAuth);
  router.Add("GET", "/api/registration/" + stem + ".fcsv",
             sessions::WithAuth(accounts,
                                [points, stem](const HttpRequest&, const Instructor&) {
                                  return Attachment(EncodeFcsv(points()), "text/csv; charset=utf-8",
                                                    stem + ".fcsv");
                                }),
             kAuth);
}

// A markups upload replaces the fiducial list: 400 naming what is wrong.
HttpResponse UploadFiducials(RegistrationService& service, const HttpRequest& request) {
  const auto format = request.query.find("format");
  if (format == request.query.end() || (format->second != "mrk.json" && format->second != "fcsv")) {
    return server::net::ErrorResponse(
        core::Fail("format must be \"mrk.json\" or \"fcsv\" (the markups file's kind)"));
  }
  const std::string name = "uploaded." + format->second;
  auto points = ParseMarkupsFile(request.body, name);
  if (!points.ok()) return server::net::ErrorResponse(points.error());
  auto ids = FiducialIds(*points, name);
  if (!ids.ok()) return server::net::ErrorResponse(ids.error());
  std::vector<Fiducial> fiducials;
  for (size_t i = 0; i < points->size(); ++i) fiducials.push_back({(*ids)[i], (*points)[i].lps});
  service.ReplaceFiducials(std::move(fiducials));
  return server::net::JsonResponse(service.StatusJson());
}

}  // namespace

void AddSlicerRoutes(server::net::Router& router, sessions::Accounts& accounts,
                     RegistrationService& service, std::vector<CtTarget> targets) {
  router.Add("PUT", "/api/registration/fiducials",
             sessions::WithAuth(accounts,
                                [&service](const HttpRequest& r, const Instructor&) {
                                  return UploadFiducials(service, r);
                                }),
             server::net::RouteOptions{.blocking = true});
  AddMarkupsRoutes(router, accounts, "fiducials", [&service] {
    std::vector<MarkupPoint> out;
    for (const auto& f : service.fiducials()) out.push_back({"F-" + std::to_string(f.id), f.ct});
    return out;
  });
  auto shared = std::make_shared<const std::vector<CtTarget>>(std::move(targets));
  AddMarkupsRoutes(router, accounts, "targets", [shared] {
    std::vector<MarkupPoint> out;
    for (const auto& t : *shared) out.push_back({t.name, t.ct});
    return out;
  });
  router.Add("GET", "/api/registration/transform.tfm",
             sessions::WithAuth(accounts,
                                [&service](const HttpRequest&, const Instructor&) {
                                  return Attachment(
                                      EncodeItkTfm(service.current().registration.ct_from_world),
                                      "text/plain; charset=utf-8", "TrackerToCT.tfm");
                                }),
             server::net::RouteOptions{.blocking = true});
}

}  // namespace station::server::registration
