// The reference tool end to end on the synthetic rig, against ground truth:
// the probe and the reference posed by the multi-tool estimator from noisy
// pixels, fiducials captured and solved relative to the reference, then the
// phantom (with the reference on it) moved by a known rigid motion: the
// probe tip in CT coordinates stays right; a hidden reference is reported
// and its last transform kept.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <random>

#include "server/registration/registration_service.h"
#include "server/tracking/multi_tool_estimator.h"
#include "tests/support/synthetic_rig.h"

namespace station::server::registration {
namespace {

constexpr int64_t kFrameUs = 33'333;

std::vector<Fiducial> Beads() {
  return {{1, {-60, 20, -40}}, {2, {55, 25, -35}}, {3, {0, -50, -20}},
          {4, {-30, 40, 30}},  {5, {35, -10, 45}}, {6, {5, 60, -60}}};
}

// The phantom and the reference plate screwed to it, moved together.
struct Phantom {
  core::RigidTransform world_from_ct;
  core::RigidTransform ct_from_ref;
  core::RigidTransform world_from_ref() const { return world_from_ct * ct_from_ref; }
};

class ReferenceRig {
 public:
  explicit ReferenceRig(unsigned seed)
      : rng_(seed),
        rig_(testing::MakeRig(testing::ServerRigOptions())),
        estimator_(rig_.cameras, {core::ThesisProbe(), core::DemoReference()}),
        service_(Beads(), {}, nullptr) {
    const core::ToolDefinition reference = core::DemoReference();
    service_.SetReferenceTool(reference.name, reference.tip_in_tool);
  }

  // Probe upright (as ScriptedProbePose holds it), its tip on `tip_world`.
  static core::RigidTransform ProbeAt(const Eigen::Vector3d& tip_world) {
    const Eigen::Matrix3d r =
        Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitX()).toRotationMatrix();
    return {r, tip_world};
  }

  // One instant: both tools observed with 0.5 px noise (poses filtered, as
  // the server does by default) (the reference left
  // out when hidden), estimated, fed to the service. Returns the probe pose.
  // `cameras`: how many cameras' frames the instant has (fewer: a frame lost).
  core::PoseMessage Instant(const Phantom& phantom, const Eigen::Vector3d& tip_world,
                            bool reference_hidden = false, size_t cameras = SIZE_MAX) {
    std::vector<core::ToolDefinition> tools{core::ThesisProbe()};
    std::vector<core::RigidTransform> poses{ProbeAt(tip_world)};
    if (!reference_hidden) {
      tools.push_back(core::DemoReference());
      poses.push_back(phantom.world_from_ref());
    }
    tracking::FrameSet set;
    set.t_us = t_us_;
    for (size_t c = 0; c < std::min(cameras, rig_.cameras.size()); ++c) {
      tracking::TimedFrame f;
      f.camera_index = c;
      f.frame = testing::ObserveTools(rig_, c, tools, poses, 0, t_us_, 0.5, rng_);
      set.frames.push_back(std::move(f));
    }
    const auto estimated = estimator_.Estimate(set);
    EXPECT_EQ(estimated.size(), 2u);
    // In tool order, as the server hands them on: the probe's tip is taken
    // through the reference pose that comes after it.
    service_.OnPose(estimated[0], t_us_);
    reference_message_ = service_.OnReferencePose(estimated[1], t_us_);
    t_us_ += kFrameUs;
    return estimated[0];
  }

  RegistrationService& service() { return service_; }
  int64_t now_us() const { return t_us_; }
  const std::optional<std::string>& reference_message() const { return reference_message_; }

 private:
  std::mt19937 rng_;
  testing::Rig rig_;
  tracking::MultiToolEstimator estimator_;
  RegistrationService service_;
  int64_t t_us_ = 10'000'000;
  std::optional<std::string> reference_message_;
};

// The phantom 6 cm below the workspace centre (the upright probe's markers
// stay in view on every bead), turned about the vertical.
Phantom StartPlacement(const Eigen::Vector3d& centre) {
  Phantom p;
  const Eigen::Vector3d phantom = centre + Eigen::Vector3d(0, 0, -60);
  p.world_from_ct = {Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()).toRotationMatrix(), phantom};
  // The plate beside the beads, lying flat in the world (facing the cameras).
  p.ct_from_ref =
      p.world_from_ct.Inverse() *
      core::RigidTransform{Eigen::Matrix3d::Identity(), phantom + Eigen::Vector3d(130, 40, -30)};
  return p;
}

// A bump: the phantom turned 8 deg about an oblique axis through its
// centre and shifted 35 mm.
Phantom Bumped(const Phantom& p) {
  const Eigen::Vector3d centre = p.world_from_ct.translation;
  const Eigen::Matrix3d r =
      Eigen::AngleAxisd(8.0 * M_PI / 180, Eigen::Vector3d(0.2, 0.4, 1).normalized())
          .toRotationMatrix();
  const core::RigidTransform motion{r, centre - r * centre + Eigen::Vector3d(25, -20, 15)};
  return {motion * p.world_from_ct, p.ct_from_ref};
}

// Instants the probe rests on a point: the filters settle after the move
// to it, then the capture window (300 ms) sees the probe at rest.
constexpr int kRestInstants = 20;

// Captures every bead (the probe resting on it) and solves.
void CaptureAndSolve(ReferenceRig& rig, const Phantom& phantom) {
  for (const auto& bead : Beads()) {
    for (int i = 0; i < kRestInstants; ++i) rig.Instant(phantom, phantom.world_from_ct * bead.ct);
    auto c = rig.service().CaptureFiducial(bead.id, rig.now_us());
    ASSERT_TRUE(c.ok()) << c.error().message;
  }
  auto solved = rig.service().Solve();
  ASSERT_TRUE(solved.ok()) << solved.error().message;
  EXPECT_TRUE(solved->registration.ct_from_reference.has_value());
  EXPECT_LT(solved->registration.fre_mm, 0.5);
}

// RMS over `n` instants (after kRestInstants to settle) of the probe tip's
// CT position (through the live transform, and through the registration in
// force) from `target_ct`.
struct TipErrors {
  double live_mm, in_force_mm;
};
TipErrors TipInCt(ReferenceRig& rig, const Phantom& phantom, const Eigen::Vector3d& target_ct,
                  int n) {
  double live = 0, fixed = 0;
  int seen = 0;
  for (int i = 0; i < kRestInstants; ++i) rig.Instant(phantom, phantom.world_from_ct * target_ct);
  for (int i = 0; i < n; ++i) {
    const auto probe = rig.Instant(phantom, phantom.world_from_ct * target_ct);
    if (!probe.visible) continue;
    ++seen;
    live += (rig.service().LiveCtFromWorld() * probe.tip - target_ct).squaredNorm();
    fixed +=
        (rig.service().current().registration.ct_from_world * probe.tip - target_ct).squaredNorm();
  }
  EXPECT_EQ(seen, n);
  return {std::sqrt(live / std::max(seen, 1)), std::sqrt(fixed / std::max(seen, 1))};
}

TEST(ReferenceTool, ProbeTipStaysRightInCtWhenThePhantomIsBumped) {
  const unsigned seed = 11;
  ReferenceRig rig(seed);
  const Phantom start = StartPlacement(testing::WorkspaceCentre());
  CaptureAndSolve(rig, start);
  const Eigen::Vector3d target_ct(10, 15, -5);  // a point inside the phantom

  const TipErrors before = TipInCt(rig, start, target_ct, 30);
  // As for one tool (the multi-tool tests: 1 mm RMS), plus the registration.
  EXPECT_LT(before.live_mm, 1.0) << "seed " << seed;

  const Phantom bumped = Bumped(start);
  const TipErrors after = TipInCt(rig, bumped, target_ct, 30);
  EXPECT_LT(after.live_mm, 1.0) << "seed " << seed;
  // Without the reference the bump would put the tip centimetres off.
  EXPECT_GT(after.in_force_mm, 20.0) << "seed " << seed;
  // The figures docs/server.md quotes.
  std::printf(
      "tip in CT, RMS: %.2f mm before the bump, %.2f mm after (%.1f mm without the "
      "reference)\n",
      before.live_mm, after.live_mm, after.in_force_mm);
  const auto status = rig.service().ReferenceJson(rig.now_us());
  EXPECT_EQ(status["state"], "tracking");
}

// A frame lost in the capture window (one camera's frame only: neither
// tool posed) does not refuse the capture: each tip is taken through its
// own instant's reference pose, not the one before (seen in the browser
// tests on a loaded machine: "the reference tool is not seen").
TEST(ReferenceTool, ALostInstantInTheCaptureWindowIsNotAHiddenReference) {
  ReferenceRig rig(13);
  const Phantom start = StartPlacement(testing::WorkspaceCentre());
  const Eigen::Vector3d bead = start.world_from_ct * Beads()[0].ct;
  for (int i = 0; i < kRestInstants; ++i) rig.Instant(start, bead);
  const auto lost = rig.Instant(start, bead, /*reference_hidden=*/false, /*cameras=*/1);
  ASSERT_FALSE(lost.visible);
  EXPECT_FALSE(rig.reference_message().has_value()) << "a lost frame is not 'not seen'";
  for (int i = 0; i < 3; ++i) rig.Instant(start, bead);
  auto c = rig.service().CaptureFiducial(1, rig.now_us());
  ASSERT_TRUE(c.ok()) << c.error().message;
  ASSERT_TRUE(c->in_reference.has_value());
  const Eigen::Vector3d truth = start.world_from_ref().Inverse() * bead;
  EXPECT_LT((*c->in_reference - truth).norm(), 0.5);
}

// The phantom sliding 1 mm a frame (30 mm/s) with the probe on its bead:
// each tip is taken through its own instant's reference pose (the one before
// would put it 1 mm off), so the capture is on the bead.
TEST(ReferenceTool, ATipOnAMovingPhantomIsTakenThroughItsOwnInstant) {
  for (unsigned seed : {14u, 15u, 16u, 17u}) {
    ReferenceRig rig(seed);
    const Phantom start = StartPlacement(testing::WorkspaceCentre());
    const Fiducial bead = Beads()[1];
    Phantom now = start;
    for (int i = 0; i < 2 * kRestInstants; ++i) {
      now.world_from_ct.translation = start.world_from_ct.translation + Eigen::Vector3d(i, 0, 0);
      rig.Instant(now, now.world_from_ct * bead.ct);
    }
    auto c = rig.service().CaptureFiducial(bead.id, rig.now_us());
    ASSERT_TRUE(c.ok()) << c.error().message;
    const Eigen::Vector3d truth = start.ct_from_ref.Inverse() * bead.ct;
    const double off_mm = (*c->in_reference - truth).norm();
    std::printf("moving phantom, seed %u: capture %.3f mm from the bead, spread %.3f mm\n", seed,
                off_mm, c->spread_mm);
    EXPECT_LT(off_mm, 0.6) << "seed " << seed;
  }
}

// Fiducials captured before and after a bump still give one registration:
// each is taken relative to the reference.
TEST(ReferenceTool, CapturesSurviveAPhantomMovedBetweenThem) {
  const unsigned seed = 12;
  ReferenceRig rig(seed);
  const Phantom start = StartPlacement(testing::WorkspaceCentre());
  const Phantom bumped = Bumped(start);
  const auto beads = Beads();
  for (size_t k = 0; k < beads.size(); ++k) {
    const Phantom& now = k < 3 ? start : bumped;
    for (int i = 0; i < kRestInstants; ++i) rig.Instant(now, now.world_from_ct * beads[k].ct);
    ASSERT_TRUE(rig.service().CaptureFiducial(beads[k].id, rig.now_us()).ok());
  }
  auto solved = rig.service().Solve();
  ASSERT_TRUE(solved.ok()) << solved.error().message;
  EXPECT_LT(solved->registration.fre_mm, 0.5) << "seed " << seed;
  EXPECT_LT(TipInCt(rig, bumped, Eigen::Vector3d(0, 0, 0), 20).live_mm, 1.0) << "seed " << seed;
}

TEST(ReferenceTool, HiddenReferenceIsReportedAndTheLastTransformKept) {
  ReferenceRig rig(13);
  const Phantom start = StartPlacement(testing::WorkspaceCentre());
  CaptureAndSolve(rig, start);
  const Eigen::Vector3d centre = start.world_from_ct * Eigen::Vector3d(0, 0, 0);
  rig.Instant(start, centre);  // tracking with the solve: said at once
  ASSERT_TRUE(rig.reference_message().has_value());
  const core::RigidTransform last = rig.service().LiveCtFromWorld();

  // A hand over the reference: the probe is still tracked. Not seen from the
  // first pose 100 ms (lost_after_us) after the last visible one, sent at once.
  for (int i = 0; i < 3; ++i) {  // 33, 67, 100 ms less a microsecond
    rig.Instant(start, centre, /*reference_hidden=*/true);
    EXPECT_FALSE(rig.reference_message().has_value()) << "hidden for " << i + 1 << " frames";
  }
  rig.Instant(start, centre, /*reference_hidden=*/true);
  ASSERT_TRUE(rig.reference_message().has_value());  // the state changed: sent at once
  const auto message = nlohmann::json::parse(*rig.reference_message());
  EXPECT_EQ(message["type"], "reference");
  EXPECT_EQ(message["state"], "not_seen");
  EXPECT_EQ(message["seen"], false);
  const core::RigidTransform kept = rig.service().LiveCtFromWorld();
  EXPECT_LT((kept.translation - last.translation).norm(), 1e-9);
  EXPECT_TRUE(kept.rotation.isApprox(last.rotation, 1e-12));
  // A capture needs the reference in view.
  for (int i = 0; i < 12; ++i)
    rig.Instant(start, start.world_from_ct * Beads()[0].ct, /*reference_hidden=*/true);
  auto refused = rig.service().CaptureFiducial(1, rig.now_us());
  ASSERT_FALSE(refused.ok());
  EXPECT_EQ(refused.error().code, core::ErrorCode::kConflict);
  EXPECT_NE(refused.error().message.find("reference tool 'reference' is not seen"),
            std::string::npos);
  EXPECT_EQ(rig.service().StatusJson()["reference"]["state"], "not_seen");

  // In view again: tracking, and said so at once.
  rig.Instant(start, start.world_from_ct * Eigen::Vector3d(0, 0, 0));
  ASSERT_TRUE(rig.reference_message().has_value());
  EXPECT_EQ(nlohmann::json::parse(*rig.reference_message())["state"], "tracking");
}

}  // namespace
}  // namespace station::server::registration
