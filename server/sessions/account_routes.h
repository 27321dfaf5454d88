// REST routes of account and trainee management (docs/interfaces.md):
// who am I, the admin-only user management, and renaming or merging
// trainees.
#pragma once

#include "server/net/router.h"
#include "server/sessions/accounts.h"
#include "server/sessions/session_routes.h"
#include "server/sessions/session_service.h"

namespace station::server::sessions {

// Wraps an admin-only handler: 401 as WithAuth, then 403 for an instructor
// who is not an admin.
server::net::RouteHandler WithAdmin(Accounts& accounts, AuthedHandler handler);

// GET /api/me; GET, POST /api/users, DELETE /api/users/{id},
// POST /api/users/{id}/password (admin); GET /api/trainees,
// POST /api/trainees/{id}/rename, POST /api/trainees/{id}/merge.
void AddAccountRoutes(server::net::Router& router, Accounts& accounts, SessionService& sessions);

}  // namespace station::server::sessions
