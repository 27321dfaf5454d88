// Tests of the per-camera live status: frame counts, sequence gaps, rates
// from capture times, connections.
#include "server/net/camera_registry.h"

#include <gtest/gtest.h>

#include "tests/support/synthetic_rig.h"

namespace station::server::net {
namespace {

TEST(CameraRegistry, CountsFramesGapsAndConnections) {
  const auto rig = testing::MakeRig(testing::ServerRigOptions());
  CameraRegistry registry(rig.cameras);
  ASSERT_EQ(registry.IndexOf("right"), 1u);
  EXPECT_FALSE(registry.IndexOf("nope"));
  registry.OnConnected(1, 30, "pi-agent/1.0", 0);
  core::FrameMessage f;
  f.camera = "right";
  for (int64_t seq : {1, 2, 5, 6}) {
    f.seq = seq;
    f.t_us = seq * 33333;
    // Arrivals bunch up (10 us apart): the rate comes from capture times.
    registry.OnFrame(1, f, 200000 + seq * 10);
  }
  registry.OnClockOffset(1, -1500, 800);
  auto status = registry.Status(200000 + 6 * 10 + 1000);
  ASSERT_EQ(status.cameras.size(), 2u);
  EXPECT_FALSE(status.cameras[0].connected);
  EXPECT_EQ(status.cameras[0].last_frame_age_ms, -1);
  EXPECT_TRUE(status.cameras[1].connected);
  EXPECT_EQ(status.cameras[1].frames, 4);
  EXPECT_EQ(status.cameras[1].dropped_frames, 2);
  EXPECT_EQ(status.cameras[1].clock_offset_us, -1500);
  EXPECT_NEAR(status.cameras[1].fps, 30, 1.0);
  registry.OnDisconnected(1);
  EXPECT_FALSE(registry.Status(0).cameras[1].connected);
}

}  // namespace
}  // namespace station::server::net
