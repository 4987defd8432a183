// Issue #15: the shipped reward's optimum is the best schedule, and the check that says so can fail.

#include "hbeam/sim/reward_check.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "hbeam/sim/cell_rules.hpp"

namespace hbeam::sim {
namespace {

// The team reward shipped before issue #15 (per-step distance terms, an idle bonus and a separation
// term), recomputed from the state after each step with its old constants.
double old_team_reward(const CellParams& params, const Job& job, const CellState&, const CellState& s,
                       const StepResult&) {
  const double inv_length = 1.0 / params.beam_length;
  const double g = s.y[kGripper];
  double team = 0.0;
  if (s.gripper_phase == GripperPhase::kCarrying) {
    double nearest = params.beam_length;
    for (std::size_t i = 0; i < job.size(); ++i) {
      if (s.plates[i] != PlateStatus::kDone) nearest = std::min(nearest, std::abs(g - job[i].y));
    }
    team -= 1.0 * nearest * inv_length;
  } else if (s.gripper_phase == GripperPhase::kReturning || s.gripper_phase == GripperPhase::kGripping) {
    team += 0.05;
  }
  for (int side = 0; side < 2; ++side) {
    const std::size_t low = low_welder(side);
    const std::size_t high = low + 1;
    const std::size_t nearer = std::abs(s.y[high] - g) < std::abs(s.y[low] - g) ? high : low;
    const double shortfall = std::max(0.0, params.safe_separation + 0.5 - track_separation(s, side));
    for (std::size_t w = low; w <= high; ++w) {
      team += (w == nearer ? -0.2 * std::abs(s.y[w] - g) * inv_length : 0.0) - 0.05 * shortfall / 0.5 +
              (s.welder(w) == WelderPhase::kCooperating ? 0.05 : 0.0);
    }
  }
  const double unfinished = static_cast<double>(job.size()) - static_cast<double>(s.plates_done);
  team += -0.1 - 0.01 * unfinished;
  if (s.collided) team -= 10.0 + (params.max_steps - s.step) * (0.1 + 0.01 * unfinished);
  return team;
}

TEST(RewardCheck, TheShippedRewardNeverPaysAStall) {
  // 208 jobs: 13 of every plate count 1..16; the start and every step G starts carrying.
  RewardCheckOptions options;
  options.jobs = 208;
  options.threads = 2;
  const RewardCheckResult r = check_reward(CellParams{}, options);
  EXPECT_EQ(r.jobs, 208u);
  EXPECT_EQ(r.rule_failures, 0u);
  EXPECT_GT(r.decision_points, 208u * 8);  // 1 + plates per job: 208 + 13 * 136 = 1976.
  EXPECT_EQ(r.comparisons, r.decision_points * reward_check_variants().size());
  for (const auto& v : r.violations) ADD_FAILURE() << format_violation(v);
  EXPECT_TRUE(r.ok()) << r.violation_count << " violations";
  // A few variants do the rule's very schedule (a plate beside a welder's home needs no travel), so
  // the least margin is a tie up to rounding.
  EXPECT_GT(r.worst_margin, -1e-9) << format_violation(r.worst);
}

TEST(RewardCheck, TheOldRewardIsCaught) {
  // The audit's finding: under the old reward, parking G at a plate beat finishing the job.
  RewardCheckOptions options;
  options.jobs = 32;
  options.min_plates = 6;
  options.threads = 2;
  options.reward = old_team_reward;
  const RewardCheckResult r = check_reward(CellParams{}, options);
  EXPECT_FALSE(r.ok());
  EXPECT_GT(r.violation_count, r.decision_points / 4);
  EXPECT_LT(r.worst_margin, 0.0);
  ASSERT_FALSE(r.violations.empty());
  EXPECT_FALSE(r.violations.front().variant.empty());
}

TEST(RewardCheck, ABonusForBeingNearAPlateIsCaught) {
  // A per-step bonus for G carrying within 0.5 m of a pending plate pays hovering next to it.
  RewardCheckOptions options;
  options.jobs = 16;
  options.reward = [](const CellParams&, const Job& job, const CellState&, const CellState& s,
                      const StepResult& step) {
    double bonus = 0.0;
    if (s.gripper_phase == GripperPhase::kCarrying) {
      for (std::size_t i = 0; i < job.size(); ++i) {
        if (s.plates[i] == PlateStatus::kPending && std::abs(s.y[kGripper] - job[i].y) < 0.5) bonus = 0.2;
      }
    }
    return step.team_reward + bonus;
  };
  const RewardCheckResult r = check_reward(CellParams{}, options);
  EXPECT_FALSE(r.ok());
  EXPECT_LT(r.worst_margin, 0.0);
}

TEST(RewardCheck, AShapingGammaBelowTheTrainersIsCaught) {
  // Shaping at 0.9 judged at the trainer's 0.995 no longer telescopes: standing far from the work
  // earns (1 - 0.9) |Phi| a step, as much as the step penalty. This is why RewardParams::gamma must be
  // the trainer's discount.
  CellParams params;
  params.reward.gamma = 0.9;
  RewardCheckOptions options;
  options.jobs = 16;
  options.discount = 0.995;
  const RewardCheckResult r = check_reward(params, options);
  EXPECT_FALSE(r.ok());
  EXPECT_LT(r.worst_margin, 0.0);
}

TEST(RewardCheck, FastForwardChangesNothing) {
  RewardCheckOptions fast;
  fast.jobs = 6;
  fast.min_plates = 3;
  fast.max_plates = 8;
  RewardCheckOptions slow = fast;
  slow.fast_forward = false;
  slow.max_violations = fast.max_violations = 1000;
  slow.reward = fast.reward = old_team_reward;  // So that there are violations to compare.
  const RewardCheckResult a = check_reward(CellParams{}, fast);
  const RewardCheckResult b = check_reward(CellParams{}, slow);
  EXPECT_EQ(a.comparisons, b.comparisons);
  EXPECT_EQ(a.violation_count, b.violation_count);
  EXPECT_NEAR(a.worst_margin, b.worst_margin, 1e-9 * std::max(1.0, std::abs(b.worst_margin)));
  ASSERT_EQ(a.violations.size(), b.violations.size());
  for (std::size_t i = 0; i < a.violations.size(); ++i) {
    EXPECT_EQ(a.violations[i].variant, b.violations[i].variant);
    EXPECT_NEAR(a.violations[i].variant_return, b.violations[i].variant_return,
                1e-9 * std::max(1.0, std::abs(b.violations[i].variant_return)));
  }
}

TEST(RewardCheck, BadOptionsAreRefused) {
  RewardCheckOptions options;
  options.min_plates = 0;
  EXPECT_THROW((void)check_reward(CellParams{}, options), ConfigError);
  options.min_plates = 4;
  options.max_plates = 3;
  EXPECT_THROW((void)check_reward(CellParams{}, options), ConfigError);
  options.max_plates = 4;
  options.discount = 1.5;
  EXPECT_THROW((void)check_reward(CellParams{}, options), ConfigError);
}

}  // namespace
}  // namespace hbeam::sim
