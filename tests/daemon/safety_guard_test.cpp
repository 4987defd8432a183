// The safety guard without I/O: what it names from the reads, and what it holds of a step's moves.
#include "hbeam/daemon/safety_guard.hpp"

#include <gtest/gtest.h>

namespace hbeam::daemon {
namespace {

namespace p = hbeam::protocol;
using Reads = std::array<p::StateReply, sim::kAgentCount>;

const std::array<std::string, sim::kAgentCount> kNames{"G", "W1", "W2", "W3", "W4"};

// Every station operational and idle at y (G, W1..W4).
Reads idle_at(const std::array<double, sim::kAgentCount>& y) {
  Reads r{};
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
    r[i].state = p::StationState::kOperational;
    r[i].base_y = y[i];
    r[i].target_y = y[i];
  }
  return r;
}

constexpr std::array<bool, sim::kAgentCount> kAllRead{true, true, true, true, true};

TEST(SafetyGuard, ApartAndOperationalIsNoViolation) {
  const sim::CellParams params;
  const SafetyGuard guard(params, kNames);
  EXPECT_FALSE(guard.check_reads(idle_at({0.0, 1.0, 7.0, 1.0, 7.0}), kAllRead));
}

TEST(SafetyGuard, AStationInFaultIsNamed) {
  const sim::CellParams params;
  const SafetyGuard guard(params, kNames);
  Reads r = idle_at({0.0, 1.0, 7.0, 1.0, 7.0});
  r[3].state = p::StationState::kFault;
  r[3].fault = p::FaultCode::kServo;
  const auto v = guard.check_reads(r, kAllRead);
  ASSERT_TRUE(v);
  EXPECT_EQ(v->code, "station_fault");
  EXPECT_EQ(v->message.rfind("W3: ", 0), 0U) << v->message;
  // A station not read this step is not judged on an old read.
  auto read = kAllRead;
  read[3] = false;
  EXPECT_FALSE(guard.check_reads(r, read));
}

TEST(SafetyGuard, MatesMeasuredUnderDsafeAreASeparationViolationOnTheirTrack) {
  const sim::CellParams params;
  const SafetyGuard guard(params, kNames);
  const double close = params.safe_separation * 0.5;
  const auto v = guard.check_reads(idle_at({0.0, 1.0, 7.0, 4.0, 4.0 + close}), kAllRead);
  ASSERT_TRUE(v);
  EXPECT_EQ(v->code, "separation");
  EXPECT_NE(v->message.find("right track"), std::string::npos) << v->message;
  auto read = kAllRead;
  read[4] = false;  // one mate unread: that track is not judged
  EXPECT_FALSE(guard.check_reads(idle_at({0.0, 1.0, 7.0, 4.0, 4.0 + close}), read));
}

TEST(SafetyGuard, AMoveTowardsTheMateThatCouldComeUnderDsafeIsHeldForTheStep) {
  const sim::CellParams params;
  const SafetyGuard guard(params, kNames);
  // W1 at 2.0 would go to 3.5 while W2, at 4.2, is still there: under d_safe on the way.
  const Reads r = idle_at({0.0, 2.0, 4.2, 1.0, 7.0});
  MoveTargets targets{};
  targets[1] = 3.5;
  targets[3] = 1.5;  // the other track moves freely
  const TransitCheck t = guard.hold_in_transit(r, targets);
  EXPECT_EQ(t.holds, 1);
  EXPECT_FALSE(targets[1]) << "W1's move is held";
  ASSERT_TRUE(targets[3]);
  EXPECT_DOUBLE_EQ(*targets[3], 1.5);
  for (bool s : t.stop) EXPECT_FALSE(s);
}

TEST(SafetyGuard, AMoveAwayFromTheMateIsNeverHeld) {
  const sim::CellParams params;
  const SafetyGuard guard(params, kNames);
  const Reads r = idle_at({0.0, 2.0, 4.2, 1.0, 7.0});
  MoveTargets targets{};
  targets[1] = 1.0;  // away from W2
  targets[2] = 5.0;  // away from W1
  const TransitCheck t = guard.hold_in_transit(r, targets);
  EXPECT_EQ(t.holds, 0);
  EXPECT_TRUE(targets[1] && targets[2]);
}

TEST(SafetyGuard, MatesWhoseTargetsAlreadyCrossAreBothStopped) {
  const sim::CellParams params;
  const SafetyGuard guard(params, kNames);
  // The stations themselves are heading for each other (their own targets): holding the new moves
  // does not clear the envelope, so both are to be stopped.
  Reads r = idle_at({0.0, 2.0, 4.5, 1.0, 7.0});
  r[1].target_y = 3.8;
  r[2].target_y = 4.0;
  MoveTargets targets{};
  targets[1] = 3.8;
  const TransitCheck t = guard.hold_in_transit(r, targets);
  EXPECT_EQ(t.holds, 1);
  EXPECT_FALSE(targets[1] || targets[2]);
  EXPECT_TRUE(t.stop[1] && t.stop[2]);
  EXPECT_FALSE(t.stop[0] || t.stop[3] || t.stop[4]);
}

}  // namespace
}  // namespace hbeam::daemon
