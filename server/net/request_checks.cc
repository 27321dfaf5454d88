// Header checks: string handling only, no sockets.
#include "server/net/request_checks.h"

#include <algorithm>
#include <boost/asio/ip/address.hpp>
#include <cctype>

namespace station::server::net {
namespace {

std::string Lower(std::string_view s) {
  std::string out(s);
  std::transform(out.begin(), out.end(), out.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return out;
}

bool IsIpLiteral(const std::string& host) {
  boost::system::error_code ec;
  boost::asio::ip::make_address(host, ec);
  return !ec;
}

// Characters of a host[:port] as browsers send it.
bool PlainAuthority(std::string_view s) {
  return !s.empty() && std::all_of(s.begin(), s.end(), [](unsigned char c) {
    return std::isalnum(c) || c == '.' || c == '-' || c == ':' || c == '[' || c == ']';
  });
}

}  // namespace

std::string HostName(std::string_view authority) {
  if (!authority.empty() && authority.front() == '[') {
    const size_t close = authority.find(']');
    return Lower(authority.substr(1, close == std::string_view::npos ? close : close - 1));
  }
  const size_t colon = authority.find(':');
  if (colon != std::string_view::npos && authority.find(':', colon + 1) != std::string_view::npos)
    return Lower(authority);  // a bare IPv6 address
  return Lower(authority.substr(0, colon));
}

bool HostAllowed(std::string_view host, const std::vector<std::string>& allowed) {
  if (host.empty()) return true;
  const std::string name = HostName(host);
  if (IsIpLiteral(name)) return true;
  return std::any_of(allowed.begin(), allowed.end(),
                     [&](const std::string& a) { return a == "*" || a == name; });
}

bool OriginAllowed(std::string_view origin, std::string_view host) {
  if (origin.empty()) return true;
  const size_t scheme_end = origin.find("://");
  if (scheme_end == std::string_view::npos) return false;  // "null" (sandboxed, file:) too
  std::string_view authority = origin.substr(scheme_end + 3);
  if (authority.find('/') != std::string_view::npos) return false;
  return !host.empty() && Lower(authority) == Lower(host);
}

std::vector<std::pair<std::string, std::string>> SecurityHeaders(std::string_view host) {
  std::string connect = "'self'";
  if (PlainAuthority(host)) {
    const std::string h(host);
    connect += " ws://" + h + " wss://" + h;  // 'self' covers them only in CSP 3
  }
  return {{"X-Content-Type-Options", "nosniff"},
          {"Content-Security-Policy",
           "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
           "connect-src " +
               connect + "; object-src 'none'; base-uri 'none'; form-action 'self'; " +
               "frame-ancestors 'none'"},
          {"X-Frame-Options", "DENY"},
          {"Referrer-Policy", "no-referrer"}};
}

}  // namespace station::server::net
