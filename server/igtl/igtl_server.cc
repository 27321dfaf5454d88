// The OpenIGTLink server: an acceptor and its clients on one io_context and
// one thread. Everything that touches a client runs on that thread, so the
// clients need no locks; other threads only post to it.
#include "server/igtl/igtl_server.h"

#include <igtlMessageHeader.h>
#include <igtlStatusMessage.h>
#include <igtl_header.h>
#include <spdlog/spdlog.h>

#include <atomic>
#include <boost/asio.hpp>
#include <cmath>
#include <deque>
#include <map>
#include <mutex>
#include <optional>
#include <set>
#include <thread>

#include "core/io/clock.h"
#include "server/igtl/igtl_messages.h"

namespace station::server::igtl {
namespace {

namespace asio = boost::asio;
using tcp = asio::ip::tcp;
using Bytes = std::shared_ptr<const std::string>;

constexpr int kStatusOk = ::igtl::StatusMessage::STATUS_OK;
constexpr int kStatusNotPresent = ::igtl::StatusMessage::STATUS_NOT_PRESENT;

Bytes Share(std::string bytes) { return std::make_shared<const std::string>(std::move(bytes)); }

struct Outgoing {
  Bytes bytes;
  bool droppable = false;  // a pose; status and registration are kept
};

// What the server last knew of a tool, for GET_STATUS and new clients.
struct ToolState {
  ToolDeviceNames names;
  bool visible = false;
  std::string reason;
  int64_t t_us = 0;  // capture time of the last pose
};

}  // namespace

struct IgtlServer::Impl {
  class Client;

  explicit Impl(IgtlServerOptions o) : options(std::move(o)), acceptor(io), accept_retry(io) {}

  void Accept();
  void HandlePose(const core::PoseMessage& pose, const Eigen::Vector3d& tip_in_tool);
  void HandleRegistration(const core::RigidTransform& ct_from_world);
  void Remove(const std::shared_ptr<Client>& client);
  Bytes StatusFor(const std::string& device_name, int64_t t_us) const;

  const IgtlServerOptions options;
  asio::io_context io;
  tcp::acceptor acceptor;
  asio::steady_timer accept_retry;
  std::thread thread;
  std::set<std::shared_ptr<Client>> clients;  // I/O thread only
  std::map<std::string, ToolState> tools;     // by tool name; I/O thread only
  std::vector<Bytes> registration;            // TrackerToCT, TrackerToRAS
  uint16_t bound_port = 0;

  mutable std::mutex stats_mutex;
  IgtlServerStats counters;
  void Count(int64_t IgtlServerStats::*field, int64_t n = 1) {
    std::lock_guard lock(stats_mutex);
    counters.*field += n;
  }
};

// One connected client: its bounded queue, its rate cap and what it was last
// told about each tool's visibility.
class IgtlServer::Impl::Client : public std::enable_shared_from_this<Client> {
 public:
  Client(Impl& server, tcp::socket socket) : server_(server), socket_(std::move(socket)) {}

  void Start(const std::string& peer) {
    peer_ = peer;
    boost::system::error_code ec;
    socket_.set_option(tcp::no_delay(true), ec);
    if (server_.options.send_buffer_bytes > 0) {
      socket_.set_option(asio::socket_base::send_buffer_size(server_.options.send_buffer_bytes),
                         ec);
    }
    for (const Bytes& b : server_.registration) Enqueue({b, false});
    for (const auto& [name, tool] : server_.tools) {
      told_visible_[name] = tool.visible;
      Enqueue({server_.StatusFor(tool.names.tool, tool.t_us), false});
      Enqueue({server_.StatusFor(tool.names.tip, tool.t_us), false});
    }
    ReadHeader();
  }

  // A pose of `tool` at capture time t_us: transforms (rate capped, droppable)
  // or the status when visibility changed for this client.
  void OfferPose(const ToolState& tool, const std::string& tool_name, int64_t t_us,
                 const Bytes& tool_bytes, const Bytes& tip_bytes) {
    auto told = told_visible_.find(tool_name);
    if (told == told_visible_.end() || told->second != tool.visible) {
      told_visible_[tool_name] = tool.visible;
      Enqueue({server_.StatusFor(tool.names.tool, t_us), false});
      Enqueue({server_.StatusFor(tool.names.tip, t_us), false});
    }
    if (!tool.visible) return;
    if (!RateAllows(tool_name, t_us)) {
      server_.Count(&IgtlServerStats::poses_dropped);
      return;
    }
    Enqueue({tool_bytes, true});
    Enqueue({tip_bytes, true});
  }

  void Enqueue(Outgoing message) {
    if (closed_) return;
    if (queue_.size() >= server_.options.queue_capacity && !DropOldestPose()) {
      spdlog::warn("igtl: {} does not keep up (queue full of status messages): disconnecting",
                   peer_);
      Close();
      return;
    }
    queue_.push_back(std::move(message));
    if (!writing_) WriteNext();
  }

  void Close() {
    if (closed_) return;
    closed_ = true;
    boost::system::error_code ec;
    socket_.shutdown(tcp::socket::shutdown_both, ec);
    socket_.close(ec);
    server_.Remove(shared_from_this());
  }

 private:
  // Per tool: a pose takes the next slot (1/max_hz apart) when its capture
  // time is at most a quarter period early, so capture jitter does not halve
  // the rate; a late pose starts a new schedule. The average stays at or
  // under max_hz.
  bool RateAllows(const std::string& tool_name, int64_t t_us) {
    if (server_.options.max_hz <= 0) return true;
    const auto period_us = static_cast<int64_t>(std::llround(1e6 / server_.options.max_hz));
    auto [it, fresh] = next_due_us_.try_emplace(tool_name, t_us + period_us);
    if (fresh) return true;
    int64_t& due = it->second;
    if (t_us + period_us / 4 >= due) {
      due = t_us - due >= period_us ? t_us + period_us : due + period_us;
      return true;
    }
    // Far before the slot: the capture clock went back (a replay restarted).
    if (due - t_us > 2 * period_us) {
      due = t_us + period_us;
      return true;
    }
    return false;
  }

  // Drops the oldest pose that is not being written; false when none.
  bool DropOldestPose() {
    for (auto it = queue_.begin() + (writing_ ? 1 : 0); it != queue_.end(); ++it) {
      if (!it->droppable) continue;
      queue_.erase(it);
      server_.Count(&IgtlServerStats::poses_dropped);
      return true;
    }
    return false;
  }

  void WriteNext() {
    if (closed_ || queue_.empty()) {
      writing_ = false;
      return;
    }
    writing_ = true;
    const Bytes bytes = queue_.front().bytes;
    asio::async_write(socket_, asio::buffer(*bytes),
                      [self = shared_from_this(), bytes](boost::system::error_code ec, size_t) {
                        if (ec) {
                          self->Close();
                          return;
                        }
                        self->server_.Count(&IgtlServerStats::messages_sent);
                        self->queue_.pop_front();
                        self->WriteNext();
                      });
  }

  void ReadHeader() {
    header_ = ::igtl::MessageHeader::New();
    header_->InitPack();
    asio::async_read(socket_, asio::buffer(header_->GetPackPointer(), IGTL_HEADER_SIZE),
                     [self = shared_from_this()](boost::system::error_code ec, size_t) {
                       if (ec) {
                         if (ec != asio::error::operation_aborted) self->Close();
                         return;
                       }
                       self->OnHeader();
                     });
  }

  void OnHeader() {
    header_->Unpack();
    const auto body = static_cast<size_t>(header_->GetBodySizeToRead());
    if (body > server_.options.max_incoming_body_bytes) {
      spdlog::warn("igtl: {} sent a {} message of {} bytes (limit {}): disconnecting", peer_,
                   header_->GetDeviceType(), body, server_.options.max_incoming_body_bytes);
      Close();
      return;
    }
    body_.resize(body);
    asio::async_read(socket_, asio::buffer(body_),
                     [self = shared_from_this()](boost::system::error_code ec, size_t) {
                       if (ec) {
                         if (ec != asio::error::operation_aborted) self->Close();
                         return;
                       }
                       self->OnMessage();
                     });
  }

  // GET_STATUS gets the STATUS of the named device (the station itself for
  // an unknown or empty name); everything else is read and ignored.
  void OnMessage() {
    const std::string type = header_->GetDeviceType();
    if (type == "GET_STATUS") {
      server_.Count(&IgtlServerStats::status_requests);
      Enqueue({server_.StatusFor(header_->GetDeviceName(), core::SystemNowUs()), false});
    } else {
      server_.Count(&IgtlServerStats::messages_ignored);
      spdlog::debug("igtl: {} sent {} \"{}\": ignored", peer_, type, header_->GetDeviceName());
    }
    ReadHeader();
  }

  Impl& server_;
  tcp::socket socket_;
  std::string peer_;
  std::deque<Outgoing> queue_;
  bool writing_ = false;
  bool closed_ = false;
  std::map<std::string, bool> told_visible_;
  std::map<std::string, int64_t> next_due_us_;
  ::igtl::MessageHeader::Pointer header_;
  std::string body_;
};

void IgtlServer::Impl::Accept() {
  acceptor.async_accept([this](boost::system::error_code ec, tcp::socket socket) {
    if (ec == asio::error::operation_aborted) return;
    if (!ec) {
      boost::system::error_code peer_ec;
      const auto endpoint = socket.remote_endpoint(peer_ec);
      const std::string peer =
          peer_ec ? std::string("a client")
                  : endpoint.address().to_string() + ":" + std::to_string(endpoint.port());
      auto client = std::make_shared<Client>(*this, std::move(socket));
      clients.insert(client);
      Count(&IgtlServerStats::clients_accepted);
      Count(&IgtlServerStats::clients_connected);
      spdlog::info("igtl: {} connected", peer);
      client->Start(peer);
      Accept();
      return;
    }
    // E.g. out of file descriptors: retry after a pause rather than spin.
    spdlog::warn("igtl: accept failed: {} (retrying in 100 ms)", ec.message());
    accept_retry.expires_after(std::chrono::milliseconds(100));
    accept_retry.async_wait([this](boost::system::error_code wait_ec) {
      if (!wait_ec) Accept();
    });
  });
}

void IgtlServer::Impl::Remove(const std::shared_ptr<Client>& client) {
  if (clients.erase(client) > 0) Count(&IgtlServerStats::clients_connected, -1);
}

// `t_us`: the header timestamp (the capture time of the pose that changed
// the state, or now for an answer).
Bytes IgtlServer::Impl::StatusFor(const std::string& device_name, int64_t t_us) const {
  for (const auto& [name, tool] : tools) {
    if (device_name != tool.names.tool && device_name != tool.names.tip) continue;
    if (tool.visible) return Share(PackStatus(device_name, kStatusOk, "OK", "tracked", t_us));
    return Share(PackStatus(device_name, kStatusNotPresent, "OUT_OF_VIEW",
                            tool.reason.empty() ? "not tracked" : tool.reason, t_us));
  }
  return Share(PackStatus(device_name.empty() ? "Station" : device_name, kStatusOk, "OK",
                          "station-server", t_us));
}

void IgtlServer::Impl::HandlePose(const core::PoseMessage& pose,
                                  const Eigen::Vector3d& tip_in_tool) {
  auto [it, fresh] = tools.try_emplace(pose.tool);
  ToolState& tool = it->second;
  if (fresh) tool.names = DeviceNamesFor(pose.tool);
  tool.visible = pose.visible;
  tool.reason = pose.reason;
  tool.t_us = pose.t_us;
  Bytes tool_bytes, tip_bytes;
  if (pose.visible) {
    tool_bytes = Share(
        PackTransform(tool.names.tool, TrackerFromTool(pose, tip_in_tool).matrix(), pose.t_us));
    tip_bytes = Share(PackTransform(tool.names.tip, TrackerFromTip(pose).matrix(), pose.t_us));
  }
  // OfferPose may close (and remove) a client: iterate over a copy.
  const std::vector<std::shared_ptr<Client>> snapshot(clients.begin(), clients.end());
  for (const auto& client : snapshot) {
    client->OfferPose(tool, pose.tool, pose.t_us, tool_bytes, tip_bytes);
  }
}

void IgtlServer::Impl::HandleRegistration(const core::RigidTransform& ct_from_world) {
  Eigen::Matrix4d ct = Eigen::Matrix4d::Identity();
  ct.topLeftCorner<3, 3>() = ct_from_world.rotation;
  ct.topRightCorner<3, 1>() = ct_from_world.translation;
  const int64_t now_us = core::SystemNowUs();
  registration = {Share(PackTransform("TrackerToCT", ct, now_us)),
                  Share(PackTransform("TrackerToRAS", RasFromLps() * ct, now_us))};
  const std::vector<std::shared_ptr<Client>> snapshot(clients.begin(), clients.end());
  for (const auto& client : snapshot) {
    for (const Bytes& b : registration) client->Enqueue({b, false});
  }
}

core::Status IgtlServerOptions::Validate() const {
  if (!std::isfinite(max_hz) || max_hz < 0) {
    return core::Fail("igtl max_hz must be >= 0 (0: no cap), not " + std::to_string(max_hz));
  }
  if (queue_capacity < 4) return core::Fail("igtl queue_capacity must be at least 4");
  if (max_incoming_body_bytes == 0) return core::Fail("igtl max_incoming_body_bytes must be > 0");
  return core::OkStatus();
}

IgtlServer::IgtlServer(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}

core::Result<std::unique_ptr<IgtlServer>> IgtlServer::Start(IgtlServerOptions options) {
  STATION_CHECK(options.Validate().ok(), "IgtlServer::Start: options not validated");
  auto impl = std::make_unique<Impl>(std::move(options));
  boost::system::error_code ec;
  const auto address = asio::ip::make_address(impl->options.bind_address, ec);
  if (ec) return core::Fail("igtl: bad bind address \"" + impl->options.bind_address + "\"");
  const tcp::endpoint endpoint(address, impl->options.port);
  auto& acceptor = impl->acceptor;
  acceptor.open(endpoint.protocol(), ec);
  if (!ec) acceptor.set_option(asio::socket_base::reuse_address(true), ec);
  if (!ec) acceptor.bind(endpoint, ec);
  if (!ec) acceptor.listen(asio::socket_base::max_listen_connections, ec);
  if (ec) {
    return core::Fail("igtl: cannot listen on " + impl->options.bind_address + ":" +
                      std::to_string(impl->options.port) + ": " + ec.message());
  }
  impl->bound_port = acceptor.local_endpoint().port();
  impl->Accept();
  Impl* raw = impl.get();
  impl->thread = std::thread([raw] { raw->io.run(); });
  return std::unique_ptr<IgtlServer>(new IgtlServer(std::move(impl)));
}

IgtlServer::~IgtlServer() {
  asio::post(impl_->io, [impl = impl_.get()] {
    boost::system::error_code ec;
    impl->acceptor.close(ec);
    impl->accept_retry.cancel();
    const std::vector<std::shared_ptr<Impl::Client>> snapshot(impl->clients.begin(),
                                                              impl->clients.end());
    for (const auto& client : snapshot) client->Close();
    impl->io.stop();
  });
  if (impl_->thread.joinable()) impl_->thread.join();
}

uint16_t IgtlServer::port() const { return impl_->bound_port; }

void IgtlServer::OnPose(const core::PoseMessage& pose, const Eigen::Vector3d& tip_in_tool) {
  asio::post(impl_->io,
             [impl = impl_.get(), pose, tip_in_tool] { impl->HandlePose(pose, tip_in_tool); });
}

void IgtlServer::SetRegistration(const core::RigidTransform& ct_from_world) {
  asio::post(impl_->io,
             [impl = impl_.get(), ct_from_world] { impl->HandleRegistration(ct_from_world); });
}

IgtlServerStats IgtlServer::stats() const {
  std::lock_guard lock(impl_->stats_mutex);
  return impl_->counters;
}

}  // namespace station::server::igtl
