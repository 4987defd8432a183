#include <gtest/gtest.h>

#include <cmath>

#include "hbeam/sim/cell_rules.hpp"
#include "hbeam/sim/evaluation.hpp"
#include "hbeam/sim/fixed_policy.hpp"
#include "hbeam/sim/lowest_first_policy.hpp"
#include "hbeam/sim/job_generator.hpp"
#include "hbeam/sim/planner.hpp"
#include "scripted_controller.hpp"

namespace hbeam::sim {
namespace {

using testing::make_job;

TEST(LowerBound, SumsGsOwnWork) {
  const CellParams p;
  // 1.25: 30 + 2*6 = 42; 0.05: 30; 7.9: 30 + 2*39 = 108; 0.3: 30 + 2*1 = 32.
  EXPECT_EQ(lower_bound_steps(p, make_job({{0, 1.25}})), 42);
  EXPECT_EQ(lower_bound_steps(p, make_job({{0, 0.05}})), 30);
  EXPECT_EQ(lower_bound_steps(p, make_job({{1, 7.9}})), 108);
  EXPECT_EQ(lower_bound_steps(p, make_job({{1, 0.3}})), 32);
  EXPECT_EQ(lower_bound_steps(p, make_job({{0, 1.25}, {0, 0.05}, {1, 7.9}, {1, 0.3}})), 212);
}

TEST(FixedPolicy, ExactMakespanOnASmallJob) {
  // Plates: A (left, 2.0), B (right, 1.0). G grips (1-10), goes to the nearest, B: 5 steps, there at
  // step 15. Only then W3 is called (nearest on the right, 1.0 away): 3 steps (16-18), 0.9 is within
  // 0.1. Rivet/weld 19-38. G returns 5 steps (39-43), grips (44-53), goes to A: 10 steps, there at 63.
  // W1 is called: 2.0 m is 7 steps (64-70). Weld 71-90. Final return: G 10 steps, W1 7, W3 3: 100.
  // LB = 50 + 40 = 90; G waited 3 + 7 steps.
  Environment env;
  FixedPolicy fixed;
  const EpisodeResult r = run_episode(env, fixed, make_job({{0, 2.0}, {1, 1.0}}));
  EXPECT_TRUE(r.success);
  EXPECT_EQ(r.makespan_steps, 100);
  EXPECT_EQ(r.lb_steps, 90);
  EXPECT_EQ(r.wait_steps, 10);
}

TEST(FixedPolicy, TheMateYieldsAndNobodyCollides) {
  // Left plates at 6.5 then 7.2 (ascending: G serves 6.5 first). W2 (8.0) is nearest for 6.5 and
  // for 7.2 only W2 can serve it: W1 stays below.
  Environment env;
  FixedPolicy fixed;
  const EpisodeResult r = run_episode(env, fixed, make_job({{0, 6.5}, {0, 7.2}, {0, 5.0}}));
  EXPECT_TRUE(r.success);
  EXPECT_FALSE(r.collision);
}

TEST(Yardsticks, NeverCollideOnRandomJobsOf1To16Plates) {
  const CellParams p;
  const auto jobs = standard_jobs(p, 1, 16, 25, 99);
  for (const auto& factory : {ControllerFactory([] { return std::make_unique<FixedPolicy>(); }),
                              ControllerFactory([] { return std::make_unique<Planner>(); }),
                              ControllerFactory([] { return std::make_unique<LowestFirstPolicy>(); })}) {
    const auto groups = evaluate_jobs(p, jobs, factory, 2);
    ASSERT_EQ(groups.size(), 16u);
    for (const auto& g : groups) {
      EXPECT_EQ(g.collisions, 0u) << g.plates << " plates";
      EXPECT_EQ(g.successes, g.jobs) << g.plates << " plates";
    }
  }
}

TEST(Planner, WithinTwoPercentOfLBOn6To10Plates) {
  const CellParams p;
  const auto groups = evaluate_jobs(
      p, standard_jobs(p, 6, 10, 40, 2026), [] { return std::make_unique<Planner>(); }, 2);
  double makespan = 0.0;
  double lb = 0.0;
  for (const auto& g : groups) {
    makespan += g.mean_makespan_steps;
    lb += g.mean_lb_steps;
    EXPECT_LE(g.makespan_over_lb, 1.02) << g.plates << " plates";
  }
  EXPECT_LE(makespan / lb, 1.02);
}

TEST(LowestFirstPolicy, MeetsTheLowerBoundOnRandomJobs) {
  // G always goes out to the lowest pending plate, where a welder of that beam already waits: no
  // wait ever lengthens G's own work, so the makespan is LB exactly (workcell.md: LB is tight).
  const CellParams p;
  const auto jobs = standard_jobs(p, 1, 16, 20, 321);
  for (const auto& g : evaluate_jobs(p, jobs, [] { return std::make_unique<LowestFirstPolicy>(); }, 2)) {
    EXPECT_EQ(g.successes, g.jobs) << g.plates << " plates";
    EXPECT_DOUBLE_EQ(g.mean_makespan_steps, g.mean_lb_steps) << g.plates << " plates";
  }
}

TEST(LowestFirstPolicy, LeavesAPlatePastTheLowWeldersReachToTheHighOne) {
  // 7.05 m is 0.05 m past W1's range: W2 comes down to it and W1 keeps d_safe below.
  const CellParams p;
  const Job job = make_job({{0, 7.05}});
  CellState s = initial_state(p, job);
  s.y = {0.0, 7.0, 8.0, 0.0, 8.0};
  EXPECT_DOUBLE_EQ(lowest_first_welder_target(p, job, s, kW2), 7.05);
  EXPECT_NEAR(lowest_first_welder_target(p, job, s, kW1), 6.05, 1e-12);
  EXPECT_DOUBLE_EQ(lowest_first_welder_target(p, job, s, kW4), 8.0);  // Nothing on the right: home.
  Environment env(p);
  LowestFirstPolicy rule;
  const EpisodeResult r = run_episode(env, rule, job);
  EXPECT_TRUE(r.success);
  EXPECT_EQ(r.makespan_steps, r.lb_steps);
}

TEST(Planner, BeatsTheFixedPolicy) {
  const CellParams p;
  const auto jobs = standard_jobs(p, 8, 8, 30, 5);
  const auto fixed = evaluate_jobs(p, jobs, [] { return std::make_unique<FixedPolicy>(); });
  const auto planner = evaluate_jobs(p, jobs, [] { return std::make_unique<Planner>(); });
  EXPECT_LT(planner[0].mean_makespan_steps, fixed[0].mean_makespan_steps);
}

TEST(Planner, ReplansWhenThePlanIsLeft) {
  // Start the planner mid-job from a state its plan did not produce: it must still finish.
  const CellParams p;
  const Job job = generate_job(8, 77, p);
  Environment env(p);
  env.reset(job);
  FixedPolicy fixed;
  fixed.reset(p, job, env.state());
  Actions a{};
  while (env.state().plates_done < 3) {
    fixed.decide(p, job, env.state(), a);
    (void)env.step(a);
  }
  Planner planner;
  planner.reset(p, job, env.state());
  while (!env.done()) {
    planner.decide(p, job, env.state(), a);
    (void)env.step(a);
  }
  EXPECT_TRUE(env.result().success);
}

TEST(Evaluation, ResultsDoNotDependOnThreads) {
  const CellParams p;
  const auto jobs = standard_jobs(p, 6, 7, 10, 3);
  const auto one = evaluate_jobs(
      p, jobs, [] { return std::make_unique<Planner>(); }, 1);
  const auto two = evaluate_jobs(
      p, jobs, [] { return std::make_unique<Planner>(); }, 2);
  ASSERT_EQ(one.size(), two.size());
  for (std::size_t i = 0; i < one.size(); ++i) EXPECT_EQ(one[i].makespans, two[i].makespans);
}

TEST(Evaluation, MeanTeamRewardIsTheEpisodesSummedTeamReward) {
  const CellParams p;
  const auto jobs = standard_jobs(p, 6, 6, 4, 11);
  double expected = 0.0;
  for (const auto& job : jobs) {
    Environment env(p);
    FixedPolicy fixed;
    env.reset(job);
    fixed.reset(p, job, env.state());
    Actions a{};
    while (!env.done()) {
      a.fill(0.0);
      fixed.decide(p, job, env.state(), a);
      expected += env.step(a).team_reward;
    }
  }
  expected /= static_cast<double>(jobs.size());
  const auto groups = evaluate_jobs(p, jobs, [] { return std::make_unique<FixedPolicy>(); }, 2);
  ASSERT_EQ(groups.size(), 1u);
  EXPECT_NEAR(groups[0].mean_team_reward, expected, 1e-9 * std::abs(expected));
  // A scheduler that never moves earns less than one that finishes the same jobs.
  const auto still = evaluate_jobs(p, jobs, [] {
    return std::make_unique<testing::ScriptedController>(
        [](const CellParams&, const Job&, const CellState&, Actions& a) { a.fill(0.0); });
  });
  EXPECT_LT(still[0].mean_team_reward, groups[0].mean_team_reward);
}

TEST(Evaluation, FailedJobsCountAtTheCap) {
  const CellParams p;
  const auto groups = evaluate_jobs(p, {make_job({{0, 3.0}})}, [] {
    return std::make_unique<testing::ScriptedController>(
        [](const CellParams&, const Job&, const CellState&, Actions& a) { a.fill(0.0); });
  });
  ASSERT_EQ(groups.size(), 1u);
  EXPECT_EQ(groups[0].successes, 0u);
  EXPECT_DOUBLE_EQ(groups[0].mean_makespan_steps, 2500.0);
  // LB of 3.0: 30 + 2 * 15 = 60.
  EXPECT_DOUBLE_EQ(groups[0].makespan_over_lb, 2500.0 / 60.0);
}

}  // namespace
}  // namespace hbeam::sim
