// Tests of the reference frame against known motions: the live CT-to-world
// transform follows the reference, the views' correction undoes the motion,
// a lost or stale reference keeps the last transform and says so.
#include "server/registration/reference_frame.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>

namespace station::server::registration {
namespace {

constexpr int64_t kMs = 1000;

core::RigidTransform Transform(double angle_rad, const Eigen::Vector3d& axis,
                               const Eigen::Vector3d& t) {
  return {Eigen::AngleAxisd(angle_rad, axis.normalized()).toRotationMatrix(), t};
}

// A pose message of the reference at world_from_ref, its tip at `tip_in_tool`.
core::PoseMessage RefPose(const core::RigidTransform& world_from_ref,
                          const Eigen::Vector3d& tip_in_tool, bool visible = true) {
  core::PoseMessage p;
  p.tool = "reference";
  p.visible = visible;
  p.rotation = Eigen::Quaterniond(world_from_ref.rotation);
  p.tip = world_from_ref * tip_in_tool;
  return p;
}

TEST(ReferenceFrame, WithoutAReferenceTheRegistrationStaysInTheWorld) {
  ReferenceFrame none;
  const core::RigidTransform in_force = Transform(0.3, {0, 0, 1}, {10, 20, 30});
  none.Anchor(std::nullopt, in_force);
  none.Observe(RefPose(core::RigidTransform::Identity(), Eigen::Vector3d::Zero()), 0);
  EXPECT_EQ(none.State(0), ReferenceState::kNone);
  EXPECT_TRUE(none.LiveCtFromWorld().translation.isApprox(in_force.translation));
  EXPECT_EQ(none.StatusJson(0)["views_from_world"], nullptr);
}

TEST(ReferenceFrame, NotAnchoredSaysSo) {
  ReferenceFrame frame("reference");
  frame.Anchor(std::nullopt, core::RigidTransform::Identity());
  frame.Observe(RefPose(core::RigidTransform::Identity(), Eigen::Vector3d::Zero()), 0);
  EXPECT_TRUE(frame.Seen(0));
  EXPECT_EQ(frame.State(0), ReferenceState::kNotRegistered);
  EXPECT_EQ(frame.StatusJson(0)["state"], "not_registered");
}

// The phantom and its reference moved by a known motion M: a CT point's
// world position moves by M, and the live transform still maps it back; the
// views' correction takes the moved world back to the world at the solve.
TEST(ReferenceFrame, FollowsAKnownMotionOfThePhantom) {
  const Eigen::Vector3d tip_in_tool(5, -3, -30);
  const core::RigidTransform world_from_ct = Transform(0.7, {1, 2, 3}, {100, -50, 300});
  const core::RigidTransform ct_from_ref = Transform(-0.4, {0, 1, 1}, {80, -80, 60});
  const core::RigidTransform world_from_ref = world_from_ct * ct_from_ref;
  ReferenceFrame frame("reference", tip_in_tool);
  frame.Observe(RefPose(world_from_ref, tip_in_tool), 0);
  frame.Anchor(ct_from_ref, world_from_ct.Inverse());
  EXPECT_EQ(frame.State(0), ReferenceState::kTracking);

  const core::RigidTransform motion = Transform(0.17, {0.3, -1, 0.2}, {25, -40, 12});
  frame.Observe(RefPose(motion * world_from_ref, tip_in_tool), 33 * kMs);
  const Eigen::Vector3d target_ct(12, -7, 33);
  const Eigen::Vector3d moved_world = motion * world_from_ct * target_ct;
  EXPECT_LT((frame.LiveCtFromWorld() * moved_world - target_ct).norm(), 1e-9);
  // Drawn through the solve-time views: where the point was at the solve.
  EXPECT_LT((frame.ViewsFromWorld() * moved_world - world_from_ct * target_ct).norm(), 1e-9);
  const auto json = frame.StatusJson(33 * kMs);
  EXPECT_EQ(json["state"], "tracking");
  EXPECT_EQ(json["seen"], true);
  ASSERT_EQ(json["views_from_world"].size(), 4u);
  EXPECT_NEAR(json["views_from_world"][0][3].get<double>(), frame.ViewsFromWorld().translation.x(),
              1e-12);
}

// A registration in force without ct_from_ref (e.g. --registration FILE):
// pending until the reference is seen, then anchored there, and from then
// on it follows a known motion of the phantom.
TEST(ReferenceFrame, AnchorsAPendingRegistrationAtTheNextVisiblePose) {
  const Eigen::Vector3d tip_in_tool(5, -3, -30);
  const core::RigidTransform world_from_ct = Transform(0.7, {1, 2, 3}, {100, -50, 300});
  const core::RigidTransform ct_from_ref = Transform(-0.4, {0, 1, 1}, {80, -80, 60});
  const core::RigidTransform world_from_ref = world_from_ct * ct_from_ref;
  ReferenceFrame frame("reference", tip_in_tool);
  frame.AnchorAtNextPose(world_from_ct.Inverse());
  EXPECT_TRUE(frame.anchor_pending());
  EXPECT_EQ(frame.State(0), ReferenceState::kNotRegistered);
  EXPECT_EQ(frame.StatusJson(0)["pending"], true);

  // A hidden reference anchors nothing.
  frame.Observe(RefPose(world_from_ref, tip_in_tool, false), 10 * kMs);
  EXPECT_TRUE(frame.anchor_pending());
  EXPECT_FALSE(frame.anchored_by_last_pose());
  frame.Observe(RefPose(world_from_ref, tip_in_tool), 20 * kMs);
  EXPECT_TRUE(frame.anchored_by_last_pose());
  EXPECT_FALSE(frame.anchor_pending());
  ASSERT_TRUE(frame.ct_from_ref().has_value());
  EXPECT_LT((frame.ct_from_ref()->translation - ct_from_ref.translation).norm(), 1e-9);
  EXPECT_LT(core::RotationAngleDeg(frame.ct_from_ref()->rotation, ct_from_ref.rotation), 1e-7);
  EXPECT_EQ(frame.State(20 * kMs), ReferenceState::kTracking);
  EXPECT_EQ(frame.StatusJson(20 * kMs)["pending"], false);

  const core::RigidTransform motion = Transform(0.17, {0.3, -1, 0.2}, {25, -40, 12});
  frame.Observe(RefPose(motion * world_from_ref, tip_in_tool), 53 * kMs);
  EXPECT_FALSE(frame.anchored_by_last_pose());
  const Eigen::Vector3d target_ct(12, -7, 33);
  EXPECT_LT((frame.LiveCtFromWorld() * (motion * world_from_ct * target_ct) - target_ct).norm(),
            1e-9);

  // A solve (Anchor) cancels a pending anchor.
  ReferenceFrame other("reference", tip_in_tool);
  other.AnchorAtNextPose(world_from_ct.Inverse());
  other.Anchor(std::nullopt, world_from_ct.Inverse());
  other.Observe(RefPose(world_from_ref, tip_in_tool), 0);
  EXPECT_EQ(other.State(0), ReferenceState::kNotRegistered);
  EXPECT_EQ(other.StatusJson(0)["pending"], false);
}

TEST(ReferenceFrame, LostOrStaleKeepsTheLastTransform) {
  const core::RigidTransform ct_from_ref = Transform(0.2, {1, 0, 0}, {0, 0, 50});
  const core::RigidTransform world_from_ref = Transform(0.1, {0, 0, 1}, {300, 200, 0});
  ReferenceFrame frame("reference", Eigen::Vector3d::Zero(), {.max_age_us = 500 * kMs});
  frame.Observe(RefPose(world_from_ref, Eigen::Vector3d::Zero()), 0);
  frame.Anchor(ct_from_ref, ct_from_ref * world_from_ref.Inverse());
  const core::RigidTransform before = frame.LiveCtFromWorld();

  // Hidden: visible:false poses (their pose fields are not a measurement).
  // One lost frame is not a hidden reference; lost_after_us (100 ms) is.
  const core::PoseMessage hidden =
      RefPose(Transform(1.0, {0, 1, 0}, {0, 0, 0}), Eigen::Vector3d::Zero(), false);
  frame.Observe(hidden, 33 * kMs);
  EXPECT_EQ(frame.State(33 * kMs), ReferenceState::kTracking);
  frame.Observe(hidden, 100 * kMs);
  EXPECT_EQ(frame.State(99 * kMs), ReferenceState::kTracking);
  EXPECT_EQ(frame.State(100 * kMs), ReferenceState::kNotSeen);
  EXPECT_TRUE(frame.LiveCtFromWorld().translation.isApprox(before.translation, 1e-12));
  EXPECT_TRUE(frame.LiveCtFromWorld().rotation.isApprox(before.rotation, 1e-12));
  EXPECT_EQ(frame.StatusJson(100 * kMs)["state"], "not_seen");
  EXPECT_NE(frame.StatusJson(100 * kMs)["views_from_world"], nullptr);

  // Seen again, then no pose at all for longer than max_age_us.
  frame.Observe(RefPose(world_from_ref, Eigen::Vector3d::Zero()), 200 * kMs);
  EXPECT_EQ(frame.State(600 * kMs), ReferenceState::kTracking);
  EXPECT_EQ(frame.State(701 * kMs), ReferenceState::kNotSeen);
}

TEST(ReferenceFrame, IgnoresOtherTools) {
  ReferenceFrame frame("reference");
  core::PoseMessage probe = RefPose(core::RigidTransform::Identity(), Eigen::Vector3d::Zero());
  probe.tool = "probe";
  frame.Observe(probe, 0);
  EXPECT_FALSE(frame.Seen(0));
  EXPECT_FALSE(frame.world_from_ref().has_value());
}

}  // namespace
}  // namespace station::server::registration
