// The browser WebSocket session.
#include "server/net/live_session.h"

#include <spdlog/spdlog.h>

#include <utility>

#include "core/io/clock.h"

namespace station::server::net {
namespace {
// Status and event messages are never dropped, but a client that stopped
// reading cannot make the server hold them without bound either.
constexpr size_t kMaxOutbox = 256;
// An authenticated connection's token is checked again this often (one
// database read a second per instructor dashboard), so expiry and logout end
// its rights within about a second; a passed check vouches for kAuthLease,
// so rights also lapse when checks cannot run (a busy pool fails closed).
constexpr std::chrono::milliseconds kAuthRecheck{1000};
constexpr int64_t kAuthLeaseUs = 5'000'000;
}  // namespace

LiveSession::LiveSession(AcceptedStream&& accepted, ServerContext& context)
    : WebSocketSession(std::move(accepted), context, "live"),
      bucket_(context.options.live_messages_per_s, context.options.live_message_burst),
      recheck_timer_(executor()) {
  if (context.options.live_send_buffer_bytes > 0) {
    beast::error_code ec;
    this->socket().set_option(
        asio::socket_base::send_buffer_size(context.options.live_send_buffer_bytes), ec);
  }
}

LiveSession::~LiveSession() {
  if (counted_) context().metrics->live_clients.fetch_sub(1);
}

std::shared_ptr<LiveSession> LiveSession::SharedSelf() {
  return std::static_pointer_cast<LiveSession>(shared_from_this());
}

void LiveSession::OnOpen() {
  spdlog::debug("live {}: connected", remote());
  context().metrics->live_clients.fetch_add(1);
  counted_ = true;  // from here on the destructor balances the gauge
  context().hub->AddConnection(std::weak_ptr<Connection>(SharedSelf()));
  context().hub->AddLive(std::weak_ptr<LiveClient>(SharedSelf()));
  if (context().cameras_message) {
    Queue({std::make_shared<const std::string>(context().cameras_message()), false});
  }
  ScheduleRecheck();
  DoRead();
}

void LiveSession::Reply(std::string text) {
  Queue({std::make_shared<const std::string>(std::move(text)), false});
}

void LiveSession::OnMessage(std::string_view text, bool) {
  if (!WithinRate()) return;
  auto parsed = core::ParseBrowserMessage(text, context().limits);
  if (!parsed.ok()) {
    // Not view/shot: perhaps the auth extension, looked for only here.
    if (auto auth = core::ParseLiveAuthMessage(text, context().limits); auth.ok())
      return Authenticate(std::move(auth->token));
    spdlog::debug("live {}: rejected a message: {}", remote(), parsed.error().message);
    return Reply(core::Encode(core::ErrorMessage{parsed.error().message}));
  }
  if (!KnownView(*parsed)) return;
  if (context().on_live_message) context().on_live_message(*parsed);
}

bool LiveSession::WithinRate() {
  const int64_t now_us = core::SteadyNowUs();
  if (bucket_.Take(now_us)) return true;
  context().metrics->live_rate_limited.fetch_add(1, std::memory_order_relaxed);
  // One error a second at most: answering each dropped message would let
  // the flood grow the outbox instead.
  if (last_rate_error_us_ == INT64_MIN || now_us - last_rate_error_us_ >= 1'000'000) {
    last_rate_error_us_ = now_us;
    spdlog::warn("live {}: over {} messages per second; dropping", remote(),
                 context().options.live_messages_per_s);
    Reply(core::Encode(core::ErrorMessage{"too many messages: some were dropped"}));
  }
  return false;
}

// Only the server's own views become session events (and so metric keys).
bool LiveSession::KnownView(const core::BrowserMessage& message) {
  const auto* view = std::get_if<core::ViewMessage>(&message);
  const std::string& id = view ? view->id : std::get<core::ShotMessage>(message).view;
  if (context().known_view && context().known_view(id)) return true;
  context().metrics->live_unknown_views.fetch_add(1, std::memory_order_relaxed);
  Reply(core::Encode(core::ErrorMessage{"unknown view '" + id + "' (see GET /api/views)"}));
  return false;
}

bool LiveSession::instructor() const {
  return instructor_.load() && core::SteadyNowUs() < vouched_until_us_.load();
}

// The token is checked on the worker pool (a database read); the answer
// comes back through Post, which is thread-safe.
void LiveSession::Authenticate(std::string token) {
  auto check = context().check_instructor_token;
  if (!check || !context().run_blocking) {
    return Reply(core::Encode(core::ErrorMessage{"auth: this server has no instructor accounts"}));
  }
  const uint64_t generation = auth_generation_.fetch_add(1) + 1;
  token_ = token;
  context().run_blocking([self = SharedSelf(), check = std::move(check), token = std::move(token),
                          generation] { self->OnChecked(generation, check(token), true); });
}

void LiveSession::ScheduleRecheck() {
  recheck_timer_.expires_after(kAuthRecheck);
  recheck_timer_.async_wait([self = SharedSelf()](beast::error_code ec) {
    if (ec || self->closing()) return;
    self->Recheck();
    self->ScheduleRecheck();
  });
}

void LiveSession::Recheck() {
  auto check = context().check_instructor_token;
  if (!instructor_.load() || !check || !context().run_blocking) return;
  const uint64_t generation = auth_generation_.load();
  context().run_blocking([self = SharedSelf(), check = std::move(check), token = token_,
                          generation] { self->OnChecked(generation, check(token), false); });
}

// On a worker thread. A failed first check answers the auth; a failed
// recheck ends the rights and says why, once.
void LiveSession::OnChecked(uint64_t generation, bool ok, bool first) {
  if (generation != auth_generation_.load()) return;  // a newer auth decides
  if (ok) {
    vouched_until_us_.store(core::SteadyNowUs() + kAuthLeaseUs);
  }
  const bool was = instructor_.exchange(ok);
  std::string reply;
  if (first) {
    reply = ok ? std::string(R"({"type":"auth","ok":true})")
               : core::Encode(core::ErrorMessage{"auth: unknown or expired token"});
  } else if (was && !ok) {
    spdlog::info("live {}: instructor token expired or revoked; rights withdrawn", remote());
    reply = core::Encode(core::ErrorMessage{
        "auth: the instructor token expired or was revoked (logged out); session events are "
        "redacted from now on: log in again and send a new auth"});
  }
  if (!reply.empty()) Post({std::make_shared<const std::string>(std::move(reply)), false});
}

void LiveSession::OnEnded(beast::error_code) {
  recheck_timer_.cancel();
  context().hub->RemoveLive(this);
}

bool LiveSession::Admit(const Outgoing& message) {
  if (waiting() < context().options.live_queue_capacity) return true;
  // Drop the oldest waiting pose; if only status messages wait, a new pose is
  // the one to go.
  if (DropOldestDroppable()) {
    context().metrics->live_dropped.fetch_add(1, std::memory_order_relaxed);
    return true;
  }
  if (message.droppable) {
    context().metrics->live_dropped.fetch_add(1, std::memory_order_relaxed);
    return false;
  }
  return queued() < kMaxOutbox;
}

void LiveSession::Send(std::shared_ptr<const std::string> text, bool droppable) {
  Post({std::move(text), droppable});
}

void LiveSession::Close() {
  PostClose(websocket::close_reason(websocket::close_code::going_away, "server shutting down"));
}

void LiveSession::OnClosing() {
  recheck_timer_.cancel();
  context().hub->RemoveLive(this);
}

}  // namespace station::server::net
