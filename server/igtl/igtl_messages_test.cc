#include "server/igtl/igtl_messages.h"

#include <gtest/gtest.h>
#include <igtlMessageHeader.h>
#include <igtlStatusMessage.h>
#include <igtlTimeStamp.h>
#include <igtlTransformMessage.h>

#include <random>

#include "core/files.h"

namespace station::server::igtl {
namespace {

// Unpacks `bytes` with the library, as a client would.
::igtl::TransformMessage::Pointer UnpackTransform(const std::string& bytes) {
  auto header = ::igtl::MessageHeader::New();
  header->InitPack();
  std::copy_n(bytes.data(), header->GetPackSize(), static_cast<char*>(header->GetPackPointer()));
  header->Unpack();
  auto message = ::igtl::TransformMessage::New();
  message->SetMessageHeader(header);
  message->AllocatePack();
  std::copy(bytes.begin() + header->GetPackSize(), bytes.end(),
            static_cast<char*>(message->GetPackBodyPointer()));
  EXPECT_NE(message->Unpack(1) & ::igtl::MessageHeader::UNPACK_BODY, 0);
  return message;
}

TEST(FrameName, FollowsPlusNaming) {
  EXPECT_EQ(core::PlusFrameName("probe"), "Probe");
  EXPECT_EQ(core::PlusFrameName("hook probe"), "HookProbe");
  EXPECT_EQ(core::PlusFrameName("shaver-2"), "Shaver2");
  EXPECT_EQ(core::PlusFrameName("!!"), "Tool");
  EXPECT_EQ(DeviceNamesFor("probe").tool, "ProbeToTracker");
  EXPECT_EQ(DeviceNamesFor("probe").tip, "ProbeTipToTracker");
  // Device names hold 20 bytes at most.
  EXPECT_EQ(DeviceNamesFor("a very long tool name").tip.size(), kMaxDeviceName);
}

TEST(TrackerFromTool, PutsTheToolTipOnThePoseTip) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-200, 200);
  for (int trial = 0; trial < 50; ++trial) {
    core::PoseMessage pose;
    pose.visible = true;
    pose.rotation = Eigen::Quaterniond::UnitRandom();
    pose.tip = {u(rng), u(rng), u(rng)};
    const Eigen::Vector3d tip_in_tool(u(rng) / 4, u(rng) / 4, u(rng));
    const Eigen::Isometry3d tool = TrackerFromTool(pose, tip_in_tool);
    EXPECT_LT((tool * tip_in_tool - pose.tip).norm(), 1e-9) << "trial " << trial;
    const Eigen::Isometry3d tip = TrackerFromTip(pose);
    EXPECT_LT((tip.translation() - pose.tip).norm(), 1e-12);
    EXPECT_LT((tip.linear() - pose.rotation.toRotationMatrix()).norm(), 1e-12);
  }
}

TEST(PackTransform, RoundTripsThroughTheLibrary) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = Eigen::Quaterniond(0.9, 0.1, -0.3, 0.2).normalized().toRotationMatrix();
  m.topRightCorner<3, 1>() = Eigen::Vector3d(123.456, -78.9, 1500.25);
  const int64_t t_us = 1'765'000'000'123'456;
  auto message = UnpackTransform(PackTransform("ProbeToTracker", m, t_us));
  EXPECT_STREQ(message->GetDeviceName(), "ProbeToTracker");
  EXPECT_STREQ(message->GetDeviceType(), "TRANSFORM");
  ::igtl::Matrix4x4 got;
  message->GetMatrix(got);
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) {
      // float32 on the wire: relative 1e-7.
      EXPECT_NEAR(got[r][c], m(r, c), 1e-7 * std::max(1.0, std::abs(m(r, c))));
    }
  }
  auto stamp = ::igtl::TimeStamp::New();
  message->GetTimeStamp(stamp);
  igtlUint32 sec = 0, nsec = 0;
  stamp->GetTimeStamp(&sec, &nsec);
  EXPECT_EQ(sec, 1'765'000'000u);
  EXPECT_NEAR(nsec, 123'456'000.0, 1.0);
}

TEST(PackStatus, CarriesCodeAndText) {
  const std::string bytes = PackStatus("ProbeToTracker", 16, "OUT_OF_VIEW", "too few markers", 5);
  auto header = ::igtl::MessageHeader::New();
  header->InitPack();
  std::copy_n(bytes.data(), header->GetPackSize(), static_cast<char*>(header->GetPackPointer()));
  header->Unpack();
  EXPECT_STREQ(header->GetDeviceType(), "STATUS");
  auto message = ::igtl::StatusMessage::New();
  message->SetMessageHeader(header);
  message->AllocatePack();
  std::copy(bytes.begin() + header->GetPackSize(), bytes.end(),
            static_cast<char*>(message->GetPackBodyPointer()));
  ASSERT_NE(message->Unpack(1) & ::igtl::MessageHeader::UNPACK_BODY, 0);
  EXPECT_EQ(message->GetCode(), 16);
  EXPECT_STREQ(message->GetErrorName(), "OUT_OF_VIEW");
  EXPECT_STREQ(message->GetStatusString(), "too few markers");
}

TEST(RasFromLps, NegatesXAndY) {
  const Eigen::Vector4d lps(10, 20, 30, 1);
  EXPECT_EQ(RasFromLps() * lps, Eigen::Vector4d(-10, -20, 30, 1));
}

}  // namespace
}  // namespace station::server::igtl
