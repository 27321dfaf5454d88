// Beast-based test client.
#include "tests/support/ws_client.h"

#include <boost/asio/connect.hpp>
#include <boost/asio/executor_work_guard.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/post.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <condition_variable>
#include <deque>
#include <mutex>
#include <thread>

namespace station::testing {

namespace beast = boost::beast;
namespace http = boost::beast::http;
namespace websocket = boost::beast::websocket;
namespace net = boost::asio;
using tcp = boost::asio::ip::tcp;

struct WsClient::Impl {
  net::io_context ioc;
  websocket::stream<tcp::socket> ws{ioc};
  beast::flat_buffer buffer;
  std::thread thread;
  std::mutex mutex;
  std::condition_variable cv;
  std::deque<std::pair<std::string, int64_t>> inbox;  // text, steady us
  std::deque<std::string> outbox;
  bool writing = false;
  bool closed = false;
  int close_code = -1;
  int64_t received = 0;
  bool read = true;

  void DoRead() {
    ws.async_read(buffer, [this](beast::error_code ec, size_t) {
      std::lock_guard lock(mutex);
      if (ec) {
        closed = true;
        close_code = ec == websocket::error::closed ? static_cast<int>(ws.reason().code) : -1;
        cv.notify_all();
        return;
      }
      const int64_t now_us = std::chrono::duration_cast<std::chrono::microseconds>(
                                 std::chrono::steady_clock::now().time_since_epoch())
                                 .count();
      inbox.emplace_back(beast::buffers_to_string(buffer.cdata()), now_us);
      ++received;
      buffer.consume(buffer.size());
      cv.notify_all();
      DoRead();
    });
  }
  void DoWrite() {
    writing = true;
    ws.text(true);
    ws.async_write(net::buffer(outbox.front()), [this](beast::error_code ec, size_t) {
      outbox.pop_front();
      writing = false;
      if (!ec && !outbox.empty()) DoWrite();
    });
  }
};

WsClient::WsClient(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}

std::unique_ptr<WsClient> WsClient::Connect(uint16_t port, const WsConnectOptions& options,
                                            std::string* error, int* http_status) {
  auto impl = std::make_unique<Impl>();
  impl->read = options.read;
  beast::error_code ec;
  auto& socket = impl->ws.next_layer();
  socket.open(tcp::v4(), ec);
  if (options.receive_buffer_bytes > 0) {
    socket.set_option(net::socket_base::receive_buffer_size(options.receive_buffer_bytes), ec);
  }
  socket.connect(tcp::endpoint(net::ip::make_address("127.0.0.1"), port), ec);
  if (ec) {
    if (error) *error = "connect: " + ec.message();
    return nullptr;
  }
  impl->ws.set_option(websocket::stream_base::decorator(
      [token = options.bearer_token](websocket::request_type& req) {
        if (!token.empty()) req.set(http::field::authorization, "Bearer " + token);
      }));
  websocket::response_type response;
  impl->ws.handshake(response, "127.0.0.1:" + std::to_string(port), options.target, ec);
  if (ec) {
    if (error) *error = "handshake: " + ec.message();
    if (http_status) *http_status = static_cast<int>(response.result_int());
    return nullptr;
  }
  Impl* raw = impl.get();
  if (options.read) raw->DoRead();
  raw->thread = std::thread([raw] {
    auto guard = net::make_work_guard(raw->ioc);
    raw->ioc.run();
  });
  return std::unique_ptr<WsClient>(new WsClient(std::move(impl)));
}

WsClient::~WsClient() {
  impl_->ioc.stop();
  if (impl_->thread.joinable()) impl_->thread.join();
}

void WsClient::Send(std::string text) {
  net::post(impl_->ioc, [impl = impl_.get(), text = std::move(text)]() mutable {
    impl->outbox.push_back(std::move(text));
    if (!impl->writing) impl->DoWrite();
  });
}

std::optional<std::pair<std::string, int64_t>> WsClient::NextTimed(
    std::chrono::milliseconds timeout) {
  std::unique_lock lock(impl_->mutex);
  impl_->cv.wait_for(lock, timeout, [&] { return !impl_->inbox.empty() || impl_->closed; });
  if (impl_->inbox.empty()) return std::nullopt;
  auto m = std::move(impl_->inbox.front());
  impl_->inbox.pop_front();
  return m;
}

std::optional<std::string> WsClient::Next(std::chrono::milliseconds timeout) {
  auto m = NextTimed(timeout);
  if (!m) return std::nullopt;
  return std::move(m->first);
}

int WsClient::WaitClosed(std::chrono::milliseconds timeout) {
  std::unique_lock lock(impl_->mutex);
  impl_->cv.wait_for(lock, timeout, [&] { return impl_->closed; });
  return impl_->closed ? impl_->close_code : -1;
}

void WsClient::Close() {
  net::post(impl_->ioc, [impl = impl_.get()] {
    impl->ws.async_close(websocket::close_code::normal, [](beast::error_code) {});
  });
  WaitClosed(std::chrono::milliseconds(1000));
}

int64_t WsClient::received() const {
  std::lock_guard lock(impl_->mutex);
  return impl_->received;
}

HttpResult HttpRequest(uint16_t port, const std::string& method, const std::string& target,
                       const std::map<std::string, std::string>& headers, const std::string& body) {
  net::io_context ioc;
  beast::tcp_stream stream(ioc);
  beast::error_code ec;
  stream.connect(tcp::endpoint(net::ip::make_address("127.0.0.1"), port), ec);
  HttpResult result;
  if (ec) return result;
  http::request<http::string_body> req(http::string_to_verb(method), target, 11);
  req.set(http::field::host, "127.0.0.1");
  for (const auto& [k, v] : headers) req.set(k, v);
  req.body() = body;
  req.prepare_payload();
  req.keep_alive(false);
  http::write(stream, req, ec);
  if (ec) return result;
  beast::flat_buffer buffer;
  http::response<http::string_body> res;
  http::read(stream, buffer, res, ec);
  if (ec && ec != http::error::end_of_stream) return result;
  result.status = static_cast<int>(res.result_int());
  result.content_type = std::string(res[http::field::content_type]);
  result.body = res.body();
  return result;
}

}  // namespace station::testing
