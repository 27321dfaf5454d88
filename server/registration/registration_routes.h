// REST routes of the live registration (spec section 3), instructor only:
//   GET    /api/registration                the CT's fiducials, captures, registration in force
//   POST   /api/registration/fiducials/{id} take the live tip as fiducial id's world position
//   DELETE /api/registration/fiducials      forget the captures
//   POST   /api/registration/solve          paired-point solve -> registration.json content
#pragma once

#include <cstdint>
#include <functional>

#include "core/io/clock.h"
#include "server/net/router.h"
#include "server/registration/registration_service.h"
#include "server/sessions/accounts.h"

namespace station::server::registration {

// `accounts` and `service` must outlive the router. `clock`: the steady
// clock the service's poses are stamped with.
void AddRegistrationRoutes(server::net::Router& router, sessions::Accounts& accounts,
                           RegistrationService& service,
                           std::function<int64_t()> clock = core::SteadyNowUs);

}  // namespace station::server::registration
