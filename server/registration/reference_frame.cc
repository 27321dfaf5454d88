// The registration relative to a reference tool: anchor, live transform, status.
#include "server/registration/reference_frame.h"

#include <utility>

namespace station::server::registration {

const char* ReferenceStateName(ReferenceState state) {
  switch (state) {
    case ReferenceState::kNone:
      return "none";
    case ReferenceState::kNotRegistered:
      return "not_registered";
    case ReferenceState::kTracking:
      return "tracking";
    case ReferenceState::kNotSeen:
      return "not_seen";
  }
  return "none";
}

ReferenceFrame::ReferenceFrame(std::string tool, const Eigen::Vector3d& tip_in_tool,
                               ReferenceFrameOptions options)
    : tool_(std::move(tool)), tip_in_tool_(tip_in_tool), options_(options) {}

void ReferenceFrame::Observe(const core::PoseMessage& pose, int64_t now_us) {
  if (!defined() || pose.tool != tool_) return;
  last_pose_us_ = now_us;
  last_visible_ = pose.visible;
  anchored_by_last_pose_ = false;
  if (!pose.visible) return;
  last_visible_us_ = now_us;
  last_visible_capture_us_ = pose.t_us;
  // Poses carry the tip's world position; the frame's origin follows from it.
  const Eigen::Matrix3d r = pose.rotation.normalized().toRotationMatrix();
  world_from_ref_ = core::RigidTransform{r, pose.tip - r * tip_in_tool_};
  if (anchor_pending_) {
    ct_from_ref_ = ct_from_world_ * *world_from_ref_;
    anchor_pending_ = false;
    anchored_by_last_pose_ = true;
  }
}

void ReferenceFrame::AnchorAtNextPose(const core::RigidTransform& ct_from_world) {
  ct_from_ref_.reset();
  ct_from_world_ = ct_from_world;
  anchor_pending_ = defined();
}

bool ReferenceFrame::Seen(int64_t now_us) const {
  if (!world_from_ref_) return false;
  if (last_visible_) return now_us - last_pose_us_ <= options_.max_age_us;
  return now_us - last_visible_us_ < options_.lost_after_us;
}

void ReferenceFrame::Anchor(std::optional<core::RigidTransform> ct_from_ref,
                            const core::RigidTransform& ct_from_world) {
  ct_from_ref_ = std::move(ct_from_ref);
  ct_from_world_ = ct_from_world;
  anchor_pending_ = false;
}

ReferenceState ReferenceFrame::State(int64_t now_us) const {
  if (!defined()) return ReferenceState::kNone;
  if (!ct_from_ref_) return ReferenceState::kNotRegistered;
  return Seen(now_us) ? ReferenceState::kTracking : ReferenceState::kNotSeen;
}

core::RigidTransform ReferenceFrame::LiveCtFromWorld() const {
  if (!ct_from_ref_ || !world_from_ref_) return ct_from_world_;
  return *ct_from_ref_ * world_from_ref_->Inverse();
}

core::RigidTransform ReferenceFrame::ViewsFromWorld() const {
  return ct_from_world_.Inverse() * LiveCtFromWorld();
}

nlohmann::json MatrixJson(const core::RigidTransform& t) {
  nlohmann::json rows = nlohmann::json::array();
  for (int i = 0; i < 3; ++i) {
    rows.push_back({t.rotation(i, 0), t.rotation(i, 1), t.rotation(i, 2), t.translation[i]});
  }
  rows.push_back({0.0, 0.0, 0.0, 1.0});
  return rows;
}

nlohmann::json ReferenceFrame::StatusJson(int64_t now_us) const {
  const ReferenceState state = State(now_us);
  nlohmann::json out{{"type", "reference"},
                     {"tool", tool_},
                     {"state", ReferenceStateName(state)},
                     {"seen", Seen(now_us)},
                     {"pending", anchor_pending_},
                     {"views_from_world", nullptr},
                     {"ct_from_world", MatrixJson(LiveCtFromWorld())}};
  if (state == ReferenceState::kTracking || state == ReferenceState::kNotSeen)
    out["views_from_world"] = MatrixJson(ViewsFromWorld());
  return out;
}

}  // namespace station::server::registration
