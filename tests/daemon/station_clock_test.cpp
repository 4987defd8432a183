// The job's clock on the live cell: the stations' steps from a base taken whenever the plan did not
// step, going on across waits, counted afresh after a stop and for a new plan (the clock-base bug of
// a job started the moment the last ended: it counted 631 steps at once).
#include "hbeam/daemon/station_clock.hpp"

#include <gtest/gtest.h>

#include <stdexcept>

namespace hbeam::daemon {
namespace {

constexpr std::uint64_t kStepUs = 100'000;

StationTimes at(std::uint64_t step, std::uint64_t offset_us = 0) {
  StationTimes t{};
  t.fill(step * kStepUs + offset_us);
  return t;
}

TEST(StationClock, CountsTheStationsStepsFromTheFirstSteppedTick) {
  StationClock c(0.1);
  EXPECT_FALSE(c.job_step_now(at(7)).has_value()) << "no base yet";
  EXPECT_EQ(c.step_tick(at(7), 0, 0), 0);
  EXPECT_EQ(c.base_job_step(), 0);
  EXPECT_EQ(c.base_plan_step(), 0);
  EXPECT_EQ(c.step_tick(at(8), 1, 1), 1);
  EXPECT_EQ(c.step_tick(at(10), 2, 2), 3) << "a late tick: two station steps passed";
  EXPECT_EQ(*c.job_step_now(at(10)), 4);
}

TEST(StationClock, TheFastestStationCounts) {
  StationClock c(0.1);
  (void)c.step_tick(at(0), 0, 0);
  StationTimes t = at(5);
  t[3] = 6 * kStepUs;  // one station a step ahead of the rest
  EXPECT_EQ(c.step_tick(t, 5, 5), 6);
}

TEST(StationClock, AWaitGoesOnFromWhereTheClockCounted) {
  // A tick the plan does not step (a station held in SAFE, a lost station) still runs cell time:
  // the new base goes on from the stations' clock, so the wait is in the makespan, not lost.
  StationClock c(0.1);
  (void)c.step_tick(at(100), 0, 0);
  (void)c.step_tick(at(110), 10, 10);
  c.interrupt();
  EXPECT_EQ(*c.job_step_now(at(115)), 16);
  EXPECT_EQ(c.step_tick(at(120), 11, 10), 0) << "a new base";
  EXPECT_EQ(c.base_job_step(), 20) << "20 station steps since the first base";
  EXPECT_EQ(c.base_plan_step(), 10);
  EXPECT_EQ(c.step_tick(at(121), 21, 11), 1);
}

TEST(StationClock, AfterARestartTheJobsOwnStepIsTheBase) {
  // A stop's time is downtime, counted apart; and a new plan must not count the last job's steps.
  StationClock c(0.1);
  (void)c.step_tick(at(0), 0, 0);
  (void)c.step_tick(at(631), 631, 631);
  c.restart();
  EXPECT_FALSE(c.job_step_now(at(700)).has_value());
  EXPECT_EQ(c.step_tick(at(700), 0, 0), 0);
  EXPECT_EQ(c.base_job_step(), 0);
  EXPECT_EQ(*c.job_step_now(at(702)), 3);
}

TEST(StationClock, StationTimeRoundsToWholeSteps) {
  StationClock c(0.1);
  (void)c.step_tick(at(0), 0, 0);
  EXPECT_EQ(c.step_tick(at(3, 40'000), 3, 3), 3);
  EXPECT_EQ(c.step_tick(at(3, 60'000), 4, 4), 4);
}

TEST(StationClock, ANonPositiveStepIsAProgrammingError) {
  EXPECT_THROW(StationClock(0.0), std::invalid_argument);
  EXPECT_THROW(StationClock(-0.1), std::invalid_argument);
}

}  // namespace
}  // namespace hbeam::daemon
