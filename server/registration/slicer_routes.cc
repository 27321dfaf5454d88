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

}  // namespace

void AddSlicerRoutes(server::net::Router& router, sessions::Accounts& accounts,
                     const RegistrationService& service, std::vector<CtTarget> targets) {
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
