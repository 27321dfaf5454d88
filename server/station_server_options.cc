// Validation of the station server's options.
#include "server/station_server_options.h"

#include <boost/asio/ip/address.hpp>

namespace station::server {
namespace {

core::Status ValidateTransport(const StationServerOptions& o) {
  if (o.tls_cert.empty() != o.tls_key.empty())
    return core::Fail("TLS needs both a certificate (--tls-cert) and its key (--tls-key)");
  boost::system::error_code ec;
  const auto address = boost::asio::ip::make_address(o.bind_address, ec);
  if (ec) return core::Fail("--bind: '" + o.bind_address + "' is not an IP address");
  if (o.tls_cert.empty() && !address.is_loopback()) {
    return core::Fail("--bind " + o.bind_address +
                      " without TLS: passwords and tokens would cross the network in clear; "
                      "add --tls auto (or --tls-cert FILE --tls-key FILE), or bind 127.0.0.1");
  }
  if (o.max_connections == 0 || o.max_connections_per_address == 0)
    return core::Fail("connection caps must be >= 1");
  if (o.read_timeout_ms <= 0 || o.write_timeout_ms <= 0 || o.failed_upgrade_delay_ms < 0)
    return core::Fail("read and write timeouts must be > 0 ms, the upgrade delay >= 0 ms");
  return core::OkStatus();
}

}  // namespace

core::Status StationServerOptions::Validate() const {
  if (agent_token.empty()) return core::Fail("the agent token must not be empty");
  if (io_threads < 1 || io_threads > 64) return core::Fail("io threads must be 1..64");
  if (worker_threads < 1 || worker_threads > 64) return core::Fail("worker threads must be 1..64");
  if (live_queue_capacity == 0) return core::Fail("live queue capacity must be > 0");
  if (live_send_buffer_bytes < 0) return core::Fail("live send buffer must be >= 0 bytes");
  if (cameras_period_ms <= 0 || ping_period_ms <= 0) return core::Fail("periods must be > 0 ms");
  if (shutdown_timeout_ms < 0) return core::Fail("shutdown timeout must be >= 0 ms");
  STATION_RETURN_IF_ERROR(ValidateTransport(*this));
  if (!calibration_card.is_null() && !calibration_card.is_object()) {
    return core::Fail("the calibration card must be a JSON object");
  }
  return tracking.Validate();
}

}  // namespace station::server
