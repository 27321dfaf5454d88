// REST routes that hand the CT's points and the registration to 3D Slicer
// (docs/slicer.md), instructor only:
//   GET /api/registration/fiducials.mrk.json | fiducials.fcsv  the CT's fiducials (LPS), "F-<id>"
//   GET /api/registration/targets.mrk.json   | targets.fcsv    the CT's targets (LPS), by name
//   GET /api/registration/transform.tfm     the registration in force as an ITK transform
//   PUT /api/registration/fiducials?format=mrk.json|fcsv  a Slicer markups body becomes the
//       CT's fiducial list (LPS or RAS; ids from the labels); the captures are forgotten
#pragma once

#include <vector>

#include "server/net/router.h"
#include "server/registration/registration_service.h"
#include "server/sessions/accounts.h"

namespace station::server::registration {

// `accounts` and `service` must outlive the router.
void AddSlicerRoutes(server::net::Router& router, sessions::Accounts& accounts,
                     RegistrationService& service, std::vector<CtTarget> targets);

}  // namespace station::server::registration
