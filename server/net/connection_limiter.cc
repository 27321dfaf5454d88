// Counters under one mutex: acquire and release are rare next to the traffic.
#include "server/net/connection_limiter.h"

#include <mutex>
#include <unordered_map>
#include <utility>

namespace station::server::net {

struct ConnectionLimiter::State {
  size_t max_total;
  size_t max_per_address;
  mutable std::mutex mutex;
  size_t total = 0;
  std::unordered_map<std::string, size_t> per_address;  // only addresses with open slots

  void Release(const std::string& address) {
    std::lock_guard lock(mutex);
    --total;
    auto it = per_address.find(address);
    if (--it->second == 0) per_address.erase(it);
  }
};

// What a slot holds: the state to give it back to.
struct ConnectionLimiter::Slot {
  Slot(std::shared_ptr<State> s, std::string a) : state(std::move(s)), address(std::move(a)) {}
  ~Slot() { state->Release(address); }
  Slot(const Slot&) = delete;
  Slot& operator=(const Slot&) = delete;
  std::shared_ptr<State> state;
  std::string address;
};

ConnectionLimiter::ConnectionLimiter(size_t max_total, size_t max_per_address)
    : state_(std::make_shared<State>()) {
  state_->max_total = max_total;
  state_->max_per_address = max_per_address;
}

std::shared_ptr<const void> ConnectionLimiter::TryAcquire(const std::string& address) {
  {
    std::lock_guard lock(state_->mutex);
    if (state_->total >= state_->max_total) return nullptr;
    size_t& mine = state_->per_address[address];
    if (mine >= state_->max_per_address) return nullptr;  // mine > 0: the entry existed
    ++mine;
    ++state_->total;
  }
  return std::make_shared<const Slot>(state_, address);
}

size_t ConnectionLimiter::open() const {
  std::lock_guard lock(state_->mutex);
  return state_->total;
}

}  // namespace station::server::net
