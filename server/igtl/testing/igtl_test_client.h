// A blocking OpenIGTLink client for the tests, on the library's own
// igtl::ClientSocket and message classes (what Slicer's OpenIGTLinkIF uses),
// so the tests read our stream as an independent client would.
#pragma once

#include <igtlClientSocket.h>
#include <igtlMessageHeader.h>
#include <igtlStatusMessage.h>
#include <igtlTimeStamp.h>
#include <igtlTransformMessage.h>

#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace station::server::igtl::testing {

struct Received {
  std::string type;    // "TRANSFORM", "STATUS", ...
  std::string device;  // device name
  int64_t t_us = 0;    // header timestamp, microseconds since the epoch
  Eigen::Matrix4d matrix = Eigen::Matrix4d::Identity();  // TRANSFORM
  int code = -1;                                         // STATUS
  std::string error_name, status_text;                   // STATUS
};

class IgtlTestClient {
 public:
  static std::unique_ptr<IgtlTestClient> Connect(uint16_t port) {
    auto socket = ::igtl::ClientSocket::New();
    if (socket->ConnectToServer("127.0.0.1", port) != 0) return nullptr;
    return std::unique_ptr<IgtlTestClient>(new IgtlTestClient(socket));
  }
  ~IgtlTestClient() { socket_->CloseSocket(); }

  // The next message, or nullopt after `timeout_ms` or when closed. A
  // message whose CRC does not match is returned with type "BAD_CRC".
  std::optional<Received> Next(int timeout_ms) {
    socket_->SetReceiveTimeout(timeout_ms);
    auto header = ::igtl::MessageHeader::New();
    header->InitPack();
    if (socket_->Receive(header->GetPackPointer(), header->GetPackSize()) !=
        header->GetPackSize()) {
      return std::nullopt;
    }
    header->Unpack();
    Received out;
    out.type = header->GetDeviceType();
    out.device = header->GetDeviceName();
    auto stamp = ::igtl::TimeStamp::New();
    header->GetTimeStamp(stamp);
    igtlUint32 sec = 0, nsec = 0;
    stamp->GetTimeStamp(&sec, &nsec);
    out.t_us = static_cast<int64_t>(sec) * 1'000'000 + (static_cast<int64_t>(nsec) + 500) / 1000;
    if (out.type == "TRANSFORM") return ReadTransform(header, out);
    if (out.type == "STATUS") return ReadStatus(header, out);
    std::vector<char> skip(static_cast<size_t>(header->GetBodySizeToRead()));
    if (!skip.empty() && socket_->Receive(skip.data(), static_cast<int>(skip.size())) !=
                             static_cast<int>(skip.size())) {
      return std::nullopt;
    }
    return out;
  }

  // Sends a packed message (e.g. a GET_STATUS) as a client would.
  bool Send(::igtl::MessageBase& message) {
    message.Pack();
    return socket_->Send(message.GetPackPointer(), message.GetPackSize()) == 1;
  }

 private:
  explicit IgtlTestClient(::igtl::ClientSocket::Pointer socket) : socket_(socket) {}

  template <typename Message>
  bool ReadBody(const ::igtl::MessageHeader::Pointer& header, Message& message) {
    message->SetMessageHeader(header);
    message->AllocatePack();
    if (socket_->Receive(message->GetPackBodyPointer(), message->GetPackBodySize()) !=
        message->GetPackBodySize()) {
      return false;
    }
    return (message->Unpack(1) & ::igtl::MessageHeader::UNPACK_BODY) != 0;
  }

  std::optional<Received> ReadTransform(const ::igtl::MessageHeader::Pointer& header,
                                        Received out) {
    auto message = ::igtl::TransformMessage::New();
    if (!ReadBody(header, message)) {
      out.type = "BAD_CRC";
      return out;
    }
    ::igtl::Matrix4x4 m;
    message->GetMatrix(m);
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) out.matrix(r, c) = m[r][c];
    return out;
  }

  std::optional<Received> ReadStatus(const ::igtl::MessageHeader::Pointer& header, Received out) {
    auto message = ::igtl::StatusMessage::New();
    if (!ReadBody(header, message)) {
      out.type = "BAD_CRC";
      return out;
    }
    out.code = message->GetCode();
    out.error_name = message->GetErrorName();
    out.status_text = message->GetStatusString();
    return out;
  }

  ::igtl::ClientSocket::Pointer socket_;
};

}  // namespace station::server::igtl::testing
