// Tests of paired-point registration of two point files.
#include "calib/point_registration.h"

#include <gtest/gtest.h>

#include <random>

namespace station::calib {
namespace {

core::RigidTransform RandomTransform(std::mt19937& rng) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const Eigen::Quaterniond q(Eigen::Vector4d(u(rng), u(rng), u(rng), u(rng)).normalized());
  return core::RigidTransform::FromQuaternion(q, Eigen::Vector3d(u(rng), u(rng), u(rng)) * 300.0);
}

TEST(RegisterPointSets, RecoversTransformAndFre) {
  for (unsigned seed = 0; seed < 20; ++seed) {
    SCOPED_TRACE("seed " + std::to_string(seed));
    std::mt19937 rng(seed);
    const core::RigidTransform ct_from_world = RandomTransform(rng);
    std::uniform_real_distribution<double> u(-100.0, 100.0);
    std::normal_distribution<double> noise(0.0, 0.2);
    core::PointSet ct, world;
    for (int id = 1; id <= 6; ++id) {
      const Eigen::Vector3d w(u(rng), u(rng), u(rng));
      world.points[id] = w;
      ct.points[id] = ct_from_world * w + Eigen::Vector3d(noise(rng), noise(rng), noise(rng));
    }
    auto r = RegisterPointSets(ct, world);
    ASSERT_TRUE(r.ok()) << r.error().message;
    EXPECT_LT(
        core::RotationAngleDeg(r->registration.ct_from_world.rotation, ct_from_world.rotation),
        0.5);
    EXPECT_GT(r->registration.fre_mm, 0.05);
    EXPECT_LT(r->registration.fre_mm, 0.6);
    ASSERT_EQ(r->registration.points.size(), 6u);
    double sum2 = 0;
    for (const auto& p : r->registration.points) sum2 += p.error_mm * p.error_mm;
    EXPECT_NEAR(std::sqrt(sum2 / 6), r->registration.fre_mm, 1e-9);
    EXPECT_GT(r->fle_estimate_mm, r->registration.fre_mm);
    EXPECT_GT(r->predicted_tre_max_mm, r->predicted_tre_centroid_mm);
  }
}

TEST(RegisterPointSets, RejectsUnpairedIds) {
  core::PointSet ct, world;
  for (int id = 1; id <= 4; ++id) {
    ct.points[id] = Eigen::Vector3d(id, id * id, 3.0 * id);
    world.points[id] = ct.points[id];
  }
  world.points.erase(2);
  auto r = RegisterPointSets(ct, world);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error().message.find("point id 2 is in the CT points but not in the world points"),
            std::string::npos);
}

TEST(RegisterPointSets, RejectsTooFewAndCollinear) {
  core::PointSet two;
  two.points = {{1, {0, 0, 0}}, {2, {1, 0, 0}}};
  EXPECT_FALSE(RegisterPointSets(two, two).ok());
  core::PointSet line;
  line.points = {{1, {0, 0, 0}}, {2, {1, 0, 0}}, {3, {2, 0, 0}}, {4, {3, 0, 0}}};
  auto r = RegisterPointSets(line, line);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error().message.find("collinear"), std::string::npos);
}

}  // namespace
}  // namespace station::calib
