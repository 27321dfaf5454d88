// What every request must pass before any route sees it, as pure functions
// of its headers: the Host allow-list (DNS rebinding), the WebSocket Origin
// rule (spec section 6) and the security headers of every response.
#pragma once

#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace station::server::net {

// The host part of a Host header or an Origin's authority, lower case,
// without port or IPv6 brackets ("[::1]:8080" -> "::1").
std::string HostName(std::string_view authority);

// Whether a request with `host` (its Host header) may be served: an IP
// literal (a rebinding attack needs a DNS name), or a name in `allowed`
// (lower case; "*" allows any). An absent Host (HTTP/1.0) is allowed: every
// browser sends one.
bool HostAllowed(std::string_view host, const std::vector<std::string>& allowed);

// Whether a WebSocket upgrade with `origin` (its Origin header, "" when
// absent) and `host` comes from a page of this server: no Origin (agents,
// tools), or one whose authority is `host` (any scheme: a TLS proxy on
// loopback may sit in front).
bool OriginAllowed(std::string_view origin, std::string_view host);

// The headers every response carries: nosniff, a CSP that allows only this
// server's own scripts, styles, images (and data: previews) and WebSockets
// and no framing, no referrer. `host` (already allowed) names the
// WebSocket endpoints; left out when it has characters a Host never has.
std::vector<std::pair<std::string, std::string>> SecurityHeaders(std::string_view host);

}  // namespace station::server::net
