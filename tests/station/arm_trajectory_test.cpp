#include "hbeam/station/arm_trajectory.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace hbeam::station {
namespace {

using protocol::JointArray;
using protocol::ProgramKind;

bool within_limits(const JointArray& q) {
  for (std::size_t j = 0; j < q.size(); ++j) {
    if (std::abs(q[j]) > kJointLimits[j]) return false;
  }
  return true;
}

double norm(const JointArray& q) {
  double s = 0.0;
  for (const double x : q) s += x * x;
  return std::sqrt(s);
}

TEST(QuinticBlend, EndpointsAndMidpoint) {
  EXPECT_EQ(quintic_blend(0.0), 0.0);
  EXPECT_EQ(quintic_blend(1.0), 1.0);
  EXPECT_DOUBLE_EQ(quintic_blend(0.5), 0.5);           // symmetric: 10/8 - 15/16 + 6/32 = 0.5
  EXPECT_DOUBLE_EQ(quintic_blend(0.25), 0.103515625);  // 10/64 - 15/256 + 6/1024
  EXPECT_EQ(quintic_blend(-1.0), 0.0);
  EXPECT_EQ(quintic_blend(2.0), 1.0);
}

TEST(QuinticBlend, MonotoneWithFlatEnds) {
  double prev = 0.0;
  for (int i = 1; i <= 1000; ++i) {
    const double s = quintic_blend(i / 1000.0);
    EXPECT_GE(s, prev);
    prev = s;
  }
  // Zero slope at both ends: s(h) ~ 10 h^3.
  EXPECT_LT(quintic_blend(1e-3), 1.1e-8);
  EXPECT_GT(quintic_blend(1.0 - 1e-3), 1.0 - 1.1e-8);
}

TEST(ArmTrajectory, ProgramsStartAndEndAtZeroWithinLimits) {
  for (const auto& [kind, steps] : {std::pair{ProgramKind::kGrip, 10}, std::pair{ProgramKind::kRivet, 20},
                                    std::pair{ProgramKind::kWeld, 20}}) {
    const ArmTrajectory t(kind, static_cast<std::uint16_t>(steps));
    EXPECT_EQ(t.total_steps(), steps);
    EXPECT_EQ(t.at(0), kZeroPose);
    EXPECT_EQ(t.at(static_cast<std::uint16_t>(steps)), kZeroPose);
    double peak = 0.0;
    for (std::uint16_t s = 0; s <= steps; ++s) {
      EXPECT_TRUE(within_limits(t.at(s))) << "step " << s;
      peak = std::max(peak, norm(t.at(s)));
    }
    EXPECT_GT(peak, 0.5) << "the arm must actually move";
  }
}

TEST(ArmTrajectory, GripReachesItsTeachPointsOnSchedule) {
  // Grip weights 3, 2, 1, 2, 2 over 10 steps: approach at 3, down at 5 and 6, approach at 8, zero at 10.
  const ArmTrajectory t(ProgramKind::kGrip, 10);
  const JointArray approach{0.0, -0.6, 1.2, 0.0, 0.9, 0.0};
  const JointArray down{0.0, -0.9, 1.5, 0.0, 1.0, 0.0};
  EXPECT_EQ(t.at(3), approach);
  EXPECT_EQ(t.at(5), down);
  EXPECT_EQ(t.at(6), down);
  EXPECT_EQ(t.at(8), approach);
  // Halfway through the first segment (step 1.5 is not sampled); step 1 is s(1/3) = 0.20987654... of it.
  const double s1 = quintic_blend(1.0 / 3.0);
  EXPECT_NEAR(s1, 0.2098765432, 1e-9);
  EXPECT_NEAR(t.at(1)[1], -0.6 * s1, 1e-12);
  EXPECT_NEAR(t.at(1)[2], 1.2 * s1, 1e-12);
}

TEST(ArmTrajectory, WeldTravelsTheSeam) {
  // Weld weights 5, 10, 5 over 20 steps: seam start at 5, seam end at 15.
  const ArmTrajectory t(ProgramKind::kWeld, 20);
  EXPECT_EQ(t.at(5), (JointArray{0.4, -0.4, 0.9, 0.3, 0.8, -0.5}));
  EXPECT_EQ(t.at(15), (JointArray{-0.4, -0.4, 0.9, -0.3, 0.8, 0.5}));
  EXPECT_NEAR(t.at(10)[0], 0.0, 1e-12);  // mid-seam: s(0.5) = 0.5 between 0.4 and -0.4
}

TEST(ArmTrajectory, ShortProgramsStillEndAtZero) {
  for (std::uint16_t steps = 1; steps <= 4; ++steps) {
    const ArmTrajectory t(ProgramKind::kRivet, steps);
    EXPECT_EQ(t.at(steps), kZeroPose) << steps;
    for (std::uint16_t s = 0; s <= steps; ++s) EXPECT_TRUE(within_limits(t.at(s)));
  }
  EXPECT_EQ(ArmTrajectory(ProgramKind::kNone, 10).total_steps(), 0);
}

}  // namespace
}  // namespace hbeam::station
