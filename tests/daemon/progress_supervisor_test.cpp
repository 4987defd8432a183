// The pace checks of a running job, without a cell: a lost station's wait, re-base and fault, and a
// stall called against the lookahead's expectation or the absolute limit (issue 13: no silent stall).
#include "hbeam/daemon/progress_supervisor.hpp"

#include <gtest/gtest.h>

namespace hbeam::daemon {
namespace {

using Verdict = Supervision::Verdict;

CycleStep advanced() {
  CycleStep s;
  s.advanced = true;
  return s;
}

CycleStep lost(int agent) {
  CycleStep s;
  s.lost_agent = agent;
  return s;
}

TEST(ProgressSupervisor, ACellWithPlateEventsInTimeIsOnPace) {
  ProgressSupervisor p;
  p.begin(0, 40);
  for (int step = 0; step < 2000; ++step) {
    if (step % 60 == 30) p.on_plate_event(step, 0);
    if (step % 60 == 35) p.on_prediction(static_cast<std::uint64_t>(step), step + 60);
    ASSERT_EQ(p.observe(step, advanced(), step, 0).verdict, Verdict::kOnPace) << "step " << step;
  }
}

TEST(ProgressSupervisor, StalledOneStepPastTheExpectedEventAndItsMargin) {
  ProgressSupervisor p;
  p.begin(0, 100);
  const int edge = 100 + ProgressSupervisor::kStallMargin;
  EXPECT_EQ(p.observe(edge, advanced(), edge, 0).verdict, Verdict::kOnPace);
  const Supervision s = p.observe(edge + 1, advanced(), edge + 1, 0);
  ASSERT_EQ(s.verdict, Verdict::kStalled);
  EXPECT_EQ(s.expected_by, 100);
  EXPECT_EQ(s.since_event, edge + 1);
  EXPECT_EQ(s.stall_reason(), "no plate started or done for 151 steps (the lookahead expected one by plan step 100)");
}

TEST(ProgressSupervisor, WithoutAPredictionOnlyTheAbsoluteLimitCallsAStall) {
  ProgressSupervisor p;
  p.begin(10, -1);
  const int last_on_pace = 10 + ProgressSupervisor::kStallLimit;
  for (int step = 10; step <= last_on_pace; ++step)
    ASSERT_EQ(p.observe(step, advanced(), step, 0).verdict, Verdict::kOnPace) << "step " << step;
  const Supervision s = p.observe(last_on_pace + 1, advanced(), last_on_pace + 1, 0);
  ASSERT_EQ(s.verdict, Verdict::kStalled);
  EXPECT_EQ(s.expected_by, -1);
  EXPECT_EQ(s.stall_reason(), "no plate started or done for 401 steps");
}

TEST(ProgressSupervisor, TheEarliestExpectationSinceTheLastEventStands) {
  // A plan that stands still is predicted to reach its next event later and later: the first
  // expectation must not move, or the stall would hide behind the newer predictions.
  ProgressSupervisor p;
  p.begin(0, -1);
  p.on_prediction(1, 80);
  p.on_prediction(2, 120);
  p.on_prediction(3, 200);
  EXPECT_EQ(p.next_event_expected(), 80);
  p.on_prediction(4, 70);  // an earlier one does count
  EXPECT_EQ(p.next_event_expected(), 70);
  EXPECT_EQ(p.observe(121, advanced(), 121, 0).verdict, Verdict::kStalled);
}

TEST(ProgressSupervisor, AnAnswerAskedBeforeTheLastEventExpectsNothingAfterIt) {
  // Asked before the event, it may expect that very event: the cell would be called late at once.
  ProgressSupervisor p;
  p.begin(0, 50);
  p.on_plate_event(48, 5);  // requests 1..5 were asked before it
  EXPECT_EQ(p.next_event_expected(), -1);
  p.on_prediction(5, 50);
  EXPECT_EQ(p.next_event_expected(), -1);
  EXPECT_EQ(p.observe(200, advanced(), 200, 0).verdict, Verdict::kOnPace);
  p.on_prediction(6, 150);
  EXPECT_EQ(p.next_event_expected(), 150);
}

TEST(ProgressSupervisor, ALostStationWaitsThenReBasesThenFaultsPastItsLimitAndTravel) {
  ProgressSupervisor p;
  p.begin(0, -1);
  constexpr int kTravel = 7;
  EXPECT_EQ(p.observe(1, lost(2), 1, kTravel).verdict, Verdict::kWaitBegins);
  EXPECT_EQ(p.observe(2, lost(2), 1, kTravel).verdict, Verdict::kResync);
  for (int n = 3; n <= ProgressSupervisor::kLostLimit + kTravel; ++n) {
    const Supervision s = p.observe(n, lost(2), 1, kTravel);
    ASSERT_EQ(s.verdict, Verdict::kWaiting) << n << " steps";
    EXPECT_EQ(s.lost_steps, n);
  }
  const Supervision s = p.observe(30, lost(2), 1, kTravel);
  EXPECT_EQ(s.verdict, Verdict::kNotFollowing);
  EXPECT_EQ(s.lost_steps, ProgressSupervisor::kLostLimit + kTravel + 1);
}

TEST(ProgressSupervisor, AStationFoundAgainStartsTheNextWaitAfresh) {
  ProgressSupervisor p;
  p.begin(0, -1);
  EXPECT_EQ(p.observe(1, lost(0), 1, 0).verdict, Verdict::kWaitBegins);
  EXPECT_EQ(p.observe(2, lost(0), 1, 0).verdict, Verdict::kResync);
  EXPECT_EQ(p.observe(3, advanced(), 2, 0).verdict, Verdict::kOnPace);
  EXPECT_EQ(p.observe(4, lost(0), 2, 0).verdict, Verdict::kWaitBegins);
  EXPECT_EQ(p.observe(5, lost(0), 2, 0).verdict, Verdict::kResync) << "one re-base per wait";
}

TEST(ProgressSupervisor, HeldAndWaitingStepsAreCountedSinceTheLastEvent) {
  ProgressSupervisor p;
  p.begin(0, -1);
  CycleStep held = advanced();
  held.held = true;
  CycleStep waited;  // neither advanced nor lost: no station step passed
  for (int i = 0; i < 3; ++i) (void)p.observe(i, held, i, 0);
  (void)p.observe(3, waited, 3, 0);
  Supervision s = p.observe(4, advanced(), 4, 0);
  EXPECT_EQ(s.held, 3U);
  EXPECT_EQ(s.waiting, 1U);
  p.on_plate_event(5, 0);
  s = p.observe(5, waited, 5, 0);
  EXPECT_EQ(s.held, 0U);
  EXPECT_EQ(s.waiting, 1U);
}

TEST(ProgressSupervisor, AfterTheFallbackTheCountStartsAgainExpectingNothing) {
  ProgressSupervisor p;
  p.begin(0, 60);
  ASSERT_EQ(p.observe(111, advanced(), 111, 0).verdict, Verdict::kStalled);
  p.restart_count(111);
  EXPECT_EQ(p.next_event_expected(), -1);
  EXPECT_EQ(p.observe(300, advanced(), 300, 0).verdict, Verdict::kOnPace);
  EXPECT_EQ(p.observe(111 + ProgressSupervisor::kStallLimit + 1, advanced(), 600, 0).verdict, Verdict::kStalled);
}

TEST(ProgressSupervisor, APauseCountsAfreshKeepingWhatThePlanExpected) {
  ProgressSupervisor p;
  p.begin(0, 90);
  (void)p.observe(10, advanced(), 10, 0);
  p.begin(10, p.next_event_expected());  // resumed after a long pause: the job's step did not run on
  EXPECT_EQ(p.observe(140, advanced(), 140, 0).verdict, Verdict::kOnPace);
  EXPECT_EQ(p.observe(141, advanced(), 141, 0).verdict, Verdict::kStalled);
}

}  // namespace
}  // namespace hbeam::daemon
