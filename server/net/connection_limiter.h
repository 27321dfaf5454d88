// Caps on open connections, overall and per client address, so that one
// host (or a flood from many) cannot take every file descriptor.
#pragma once

#include <cstddef>
#include <memory>
#include <string>

namespace station::server::net {

// Thread-safe.
class ConnectionLimiter {
 public:
  ConnectionLimiter(size_t max_total, size_t max_per_address);

  // A slot for one connection from `address`, held until the last copy of
  // the returned pointer goes (it may outlive the limiter); null when either
  // cap is reached.
  std::shared_ptr<const void> TryAcquire(const std::string& address);
  size_t open() const;  // slots held now

 private:
  struct State;
  struct Slot;
  std::shared_ptr<State> state_;
};

}  // namespace station::server::net
