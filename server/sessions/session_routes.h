// REST routes of instructors and sessions (spec section 3): login, create,
// start, stop, list and get sessions, and the recorded path as JSON or CSV.
#pragma once

#include <functional>
#include <string>

#include "core/rigid_fit.h"
#include "server/net/router.h"
#include "server/sessions/accounts.h"
#include "server/sessions/session_service.h"

namespace station::server::sessions {

// Adds the routes to `router`. Every /api/sessions route needs
// `Authorization: Bearer <token>` from POST /api/login and answers 401
// without a valid, unexpired one. `accounts` and `sessions` must outlive
// the router.
// `tool_in_force` (may be empty: the thesis probe) names the tool and its
// tip offset for `?format=mha` (docs/slicer.md).
using ToolInForce = std::function<core::ToolDefinition()>;
void AddSessionRoutes(server::net::Router& router, Accounts& accounts, SessionService& sessions,
                      ToolInForce tool_in_force = {});

// Wraps an instructor-only handler: 401 (with WWW-Authenticate) without a
// valid, unexpired token. Authentication reads the database: register the
// route with RouteOptions::blocking.
using AuthedHandler =
    std::function<server::net::HttpResponse(const server::net::HttpRequest&, const Instructor&)>;
server::net::RouteHandler WithAuth(Accounts& accounts, AuthedHandler handler);

}  // namespace station::server::sessions
