// Tests of the Host allow-list, the Origin rule and the security headers.
#include "server/net/request_checks.h"

#include <gtest/gtest.h>

#include <algorithm>

#include "server/net/connection_limiter.h"

namespace station::server::net {
namespace {

const std::vector<std::string> kNames = {"localhost", "station", "station.local"};

TEST(HostAllowed, IpLiteralsAndOwnNamesOnly) {
  EXPECT_TRUE(HostAllowed("127.0.0.1:8080", kNames));
  EXPECT_TRUE(HostAllowed("10.0.0.7", kNames));
  EXPECT_TRUE(HostAllowed("[::1]:8080", kNames));
  EXPECT_TRUE(HostAllowed("LocalHost:8080", kNames));
  EXPECT_TRUE(HostAllowed("station.local:443", kNames));
  EXPECT_TRUE(HostAllowed("", kNames));  // HTTP/1.0: no browser
  // DNS rebinding: an attacker's name resolving to the station.
  EXPECT_FALSE(HostAllowed("evil.example:8080", kNames));
  EXPECT_FALSE(HostAllowed("station.evil.example", kNames));
  EXPECT_FALSE(HostAllowed("127.0.0.1.evil.example", kNames));
  EXPECT_TRUE(HostAllowed("evil.example", {"*"}));
}

TEST(HostName, StripsPortAndBrackets) {
  EXPECT_EQ(HostName("Station.Local:8080"), "station.local");
  EXPECT_EQ(HostName("[::1]:8080"), "::1");
  EXPECT_EQ(HostName("::1"), "::1");
  EXPECT_EQ(HostName("host"), "host");
}

TEST(OriginAllowed, OnlyPagesOfThisHost) {
  EXPECT_TRUE(OriginAllowed("", "127.0.0.1:8080"));  // agents and tools send none
  EXPECT_TRUE(OriginAllowed("http://127.0.0.1:8080", "127.0.0.1:8080"));
  EXPECT_TRUE(OriginAllowed("https://Station.local:8443", "station.local:8443"));
  EXPECT_FALSE(OriginAllowed("http://evil.example", "127.0.0.1:8080"));
  EXPECT_FALSE(OriginAllowed("http://127.0.0.1:9999", "127.0.0.1:8080"));  // another port
  EXPECT_FALSE(OriginAllowed("null", "127.0.0.1:8080"));
  EXPECT_FALSE(OriginAllowed("http://127.0.0.1:8080/x", "127.0.0.1:8080"));
  EXPECT_FALSE(OriginAllowed("http://127.0.0.1:8080", ""));
}

TEST(SecurityHeaders, NosniffAndNoFraming) {
  const auto headers = SecurityHeaders("127.0.0.1:8080");
  auto value = [&](const std::string& name) {
    auto it = std::find_if(headers.begin(), headers.end(),
                           [&](const auto& h) { return h.first == name; });
    return it == headers.end() ? std::string() : it->second;
  };
  EXPECT_EQ(value("X-Content-Type-Options"), "nosniff");
  const std::string csp = value("Content-Security-Policy");
  EXPECT_NE(csp.find("frame-ancestors 'none'"), std::string::npos) << csp;
  EXPECT_NE(csp.find("connect-src 'self' ws://127.0.0.1:8080 wss://127.0.0.1:8080"),
            std::string::npos)
      << csp;
  // A Host with characters no host has cannot inject directives.
  const auto odd = SecurityHeaders("a; script-src *");
  for (const auto& [name, v] : odd) EXPECT_EQ(v.find("script-src *"), std::string::npos) << v;
}

TEST(ConnectionLimiter, CapsTotalAndPerAddressAndReleases) {
  ConnectionLimiter limiter(3, 2);
  auto a1 = limiter.TryAcquire("10.0.0.1");
  auto a2 = limiter.TryAcquire("10.0.0.1");
  EXPECT_TRUE(a1 && a2);
  EXPECT_FALSE(limiter.TryAcquire("10.0.0.1"));  // per address
  auto b1 = limiter.TryAcquire("10.0.0.2");
  EXPECT_TRUE(b1);
  EXPECT_FALSE(limiter.TryAcquire("10.0.0.3"));  // total
  EXPECT_EQ(limiter.open(), 3u);
  a1.reset();
  EXPECT_EQ(limiter.open(), 2u);
  EXPECT_TRUE(limiter.TryAcquire("10.0.0.1"));  // released, and released again at once
  EXPECT_EQ(limiter.open(), 2u);
}

}  // namespace
}  // namespace station::server::net
