// The station's OpenIGTLink server (spec section 6): a TCP port that 3D
// Slicer's OpenIGTLinkIF (or any OpenIGTLink client) connects to and that
// streams each live pose as TRANSFORM messages, the tracking state as STATUS,
// and the registration in force as TrackerToCT. Boost.Asio on a thread of its
// own; the tracking thread only posts to it.
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>

#include "core/protocol.h"
#include "core/result.h"
#include "core/rigid_transform.h"

namespace station::server::igtl {

struct IgtlServerOptions {
  std::string bind_address = "127.0.0.1";
  uint16_t port = 18944;  // the OpenIGTLink (and Slicer) default; 0: any free port
  // Per client: at most this many poses a second (by capture time) go out;
  // 0: every pose.
  double max_hz = 60.0;
  // Per client: messages waiting to be written. When full, the oldest pose
  // is dropped; a client whose queue fills with messages that must not be
  // dropped (status, registration) is disconnected.
  size_t queue_capacity = 32;
  // Kernel send buffer per client: small, so a stalled client's backlog
  // sits in the bounded queue rather than in stale poses in the kernel.
  int send_buffer_bytes = 16 * 1024;
  // Largest incoming message body accepted; a client sending more is
  // disconnected.
  size_t max_incoming_body_bytes = size_t{1} << 20;

  // Error names the field: bad max_hz, zero capacity, ...
  core::Status Validate() const;
};

// Counters for tests and logs.
struct IgtlServerStats {
  int64_t clients_accepted = 0;
  int64_t clients_connected = 0;
  int64_t messages_sent = 0;
  int64_t poses_dropped = 0;  // queue full, or the rate cap
  int64_t status_requests = 0;
  int64_t messages_ignored = 0;  // incoming messages other than GET_STATUS
};

class IgtlServer {
 public:
  // Binds and starts the I/O thread. Precondition: options.Validate() ok.
  // Error when the address cannot be bound (names address and port).
  static core::Result<std::unique_ptr<IgtlServer>> Start(IgtlServerOptions options);
  ~IgtlServer();  // closes every client and joins the thread
  IgtlServer(const IgtlServer&) = delete;
  IgtlServer& operator=(const IgtlServer&) = delete;

  uint16_t port() const;

  // Thread-safe, never blocks on a client (posts to the I/O thread): a live
  // pose of the tool whose tip is `tip_in_tool` (tool frame, mm). Visible:
  // <Tool>ToTracker and <Tool>TipToTracker to every client, within its rate
  // cap. Not visible: a STATUS per name (code 16 "not present", error name
  // "OUT_OF_VIEW", the pose's reason as text) once, when the tool leaves
  // view, and STATUS OK when it is back; no TRANSFORM while out of view.
  void OnPose(const core::PoseMessage& pose, const Eigen::Vector3d& tip_in_tool);
  // Thread-safe: the registration in force (CT LPS from world, mm). Sent as
  // TrackerToCT (and TrackerToRAS, CT RAS from world, for Slicer) to every
  // client now and to each new client when it connects.
  void SetRegistration(const core::RigidTransform& ct_from_world);

  IgtlServerStats stats() const;

 private:
  struct Impl;
  explicit IgtlServer(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace station::server::igtl
