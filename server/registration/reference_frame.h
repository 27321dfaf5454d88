// The registration kept relative to a reference tool fixed to the phantom (a
// dynamic reference frame, as navigation systems use): the CT is anchored to
// the reference at a solve, and the CT-to-world transform then follows the
// reference's live pose, so moving or bumping the phantom keeps the tools
// aligned with the CT. Pure: no I/O, no clock (callers pass `now_us`).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>

#include "core/protocol.h"
#include "core/rigid_transform.h"

namespace station::server::registration {

struct ReferenceFrameOptions {
  // The reference counts as seen while its newest pose is visible and no
  // older than this (the tracking rate is ~30 Hz).
  int64_t max_age_us = 500'000;
  // Invisible poses for less than this still count as seen: a frame lost in
  // synchronisation is not a hand over the reference.
  int64_t lost_after_us = 100'000;
};

// What the reference does for the registration in force.
enum class ReferenceState {
  kNone,           // no reference tool defined: the registration is in the world
  kNotRegistered,  // defined, but the registration in force was not solved with it
  kTracking,       // the registration follows the reference's live pose
  kNotSeen,        // anchored, reference not seen: the last transform is kept
};
const char* ReferenceStateName(ReferenceState state);

// Not thread-safe: the owner (RegistrationService) holds its lock.
class ReferenceFrame {
 public:
  // `tool`: the reference tool's name, "" when the tool set has none;
  // `tip_in_tool`: its origin point, whose world position poses carry as tip.
  explicit ReferenceFrame(std::string tool = "",
                          const Eigen::Vector3d& tip_in_tool = Eigen::Vector3d::Zero(),
                          ReferenceFrameOptions options = {});

  const std::string& tool() const { return tool_; }
  bool defined() const { return !tool_.empty(); }

  // A live pose of the reference tool (others are ignored).
  void Observe(const core::PoseMessage& pose, int64_t now_us);
  // True when the newest pose is visible and fresh, or the reference has
  // been invisible for less than lost_after_us.
  bool Seen(int64_t now_us) const;
  // The last visible pose's world_from_ref, kept when the reference is lost.
  const std::optional<core::RigidTransform>& world_from_ref() const { return world_from_ref_; }
  // The capture time (t_us) of the newest visible pose (-1: none yet).
  int64_t last_visible_capture_us() const { return last_visible_capture_us_; }

  // Anchors the CT to the reference: ct_from_ref stays fixed from now on.
  // `ct_from_world` is the registration in force (what the C-arm views' P
  // are computed with); nullopt ct_from_ref: the registration is not
  // relative to the reference (kNotRegistered).
  void Anchor(std::optional<core::RigidTransform> ct_from_ref,
              const core::RigidTransform& ct_from_world);
  const std::optional<core::RigidTransform>& ct_from_ref() const { return ct_from_ref_; }
  // A registration in force without ct_from_ref (a --registration file or a
  // saved solve made before the reference existed): it is anchored at the
  // reference's next visible pose, ct_from_ref = ct_from_world *
  // world_from_ref, taking the phantom to lie where that registration put it
  // (as using it at all does). Until then the state is kNotRegistered with
  // "pending" in StatusJson. Anchor() cancels it.
  void AnchorAtNextPose(const core::RigidTransform& ct_from_world);
  bool anchor_pending() const { return anchor_pending_; }
  // Observe's result: true when this pose anchored a pending registration.
  bool anchored_by_last_pose() const { return anchored_by_last_pose_; }

  ReferenceState State(int64_t now_us) const;
  // The CT-to-world transform that follows the reference: ct_from_ref *
  // ref_from_world (last visible pose); without an anchor or pose, the
  // registration in force.
  core::RigidTransform LiveCtFromWorld() const;
  // The live world in the frame the views' P were computed in (the world at
  // the solve): views_from_world = (ct_from_world in force)^-1 *
  // LiveCtFromWorld(). A tool point x is drawn at P * views_from_world * x.
  core::RigidTransform ViewsFromWorld() const;

  // /ws/live message (docs/interfaces.md): {"type":"reference","tool",
  // "state","seen","pending","views_from_world":[[4x4]]|null,
  // "ct_from_world":[[4x4]]}.
  nlohmann::json StatusJson(int64_t now_us) const;

 private:
  std::string tool_;
  Eigen::Vector3d tip_in_tool_;
  ReferenceFrameOptions options_;
  std::optional<core::RigidTransform> world_from_ref_;
  int64_t last_pose_us_ = 0;
  int64_t last_visible_us_ = 0;
  int64_t last_visible_capture_us_ = -1;
  bool last_visible_ = false;
  std::optional<core::RigidTransform> ct_from_ref_;
  core::RigidTransform ct_from_world_;  // the registration in force
  bool anchor_pending_ = false;
  bool anchored_by_last_pose_ = false;
};

// Row-major 4x4 of a rigid transform, as JSON.
nlohmann::json MatrixJson(const core::RigidTransform& t);

}  // namespace station::server::registration
