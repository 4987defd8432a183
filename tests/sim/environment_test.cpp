// The rules of workcell.md, each on a hand-built case whose numbers are worked out in the comments.

#include "hbeam/sim/environment.hpp"

#include <gtest/gtest.h>

#include <cmath>

#include "hbeam/sim/cell_rules.hpp"
#include "hbeam/sim/controller.hpp"
#include "hbeam/sim/lowest_first_policy.hpp"
#include "scripted_controller.hpp"

namespace hbeam::sim {
namespace {

using testing::make_job;

// The reward without its arrival term, for the tests that work out the distance terms by hand.
CellParams distance_terms_only() {
  CellParams p;
  p.reward.arrival_weight = 0.0;
  return p;
}

// Steps with the given actions until the predicate holds or n steps pass; returns steps taken.
template <typename Pred>
int step_until(Environment& env, const Actions& actions, Pred pred, int n = 3000) {
  int steps = 0;
  while (!pred(env.state()) && steps < n && !env.done()) {
    (void)env.step(actions);
    ++steps;
  }
  return steps;
}

TEST(Environment, StartsWithEveryoneHomeAndGGripping) {
  Environment env;
  env.reset(make_job({{0, 2.0}}));
  const CellState& s = env.state();
  EXPECT_EQ(s.y[kGripper], 0.0);
  EXPECT_EQ(s.y[kW1], 0.0);
  EXPECT_EQ(s.y[kW2], 8.0);
  EXPECT_EQ(s.y[kW3], 0.0);
  EXPECT_EQ(s.y[kW4], 8.0);
  EXPECT_EQ(s.gripper_phase, GripperPhase::kGripping);
  // G is masked while gripping; the welders are free.
  EXPECT_EQ(env.active_mask(), (std::array<float, 5>{0, 1, 1, 1, 1}));
}

TEST(Environment, TrackRangesAndArrivalSteps) {
  const CellParams p;
  EXPECT_DOUBLE_EQ(track_range(p, kW1).max, 7.0);
  EXPECT_DOUBLE_EQ(track_range(p, kW2).min, 1.0);
  EXPECT_DOUBLE_EQ(track_range(p, kGripper).max, 8.0);
  // ceil((y - 0.1) / 0.2), with (0.3 - 0.1) / 0.2 counting as exactly one step.
  EXPECT_EQ(steps_to_arrive(p, 0.3, 0.2), 1);
  EXPECT_EQ(steps_to_arrive(p, 0.1, 0.2), 0);
  EXPECT_EQ(steps_to_arrive(p, 0.05, 0.2), 0);
  EXPECT_EQ(steps_to_arrive(p, 1.25, 0.2), 6);
  EXPECT_EQ(steps_to_arrive(p, 7.9, 0.2), 39);
}

TEST(Environment, GrippingTakesTenStepsAndActionsAreIgnored) {
  Environment env;
  env.reset(make_job({{0, 2.0}}));
  const Actions forward{1, 0, 0, 0, 0};
  for (int i = 0; i < 9; ++i) (void)env.step(forward);
  EXPECT_EQ(env.state().gripper_phase, GripperPhase::kGripping);
  EXPECT_EQ(env.state().y[kGripper], 0.0);
  (void)env.step(forward);  // Step 10 completes the grip.
  EXPECT_EQ(env.state().gripper_phase, GripperPhase::kCarrying);
  EXPECT_EQ(env.active_mask()[kGripper], 1.0f);
  (void)env.step(forward);
  EXPECT_NEAR(env.state().y[kGripper], 0.2, 1e-12);  // 1.0 * 2 m/s * 0.1 s.
  (void)env.step(Actions{-0.5, 0, 0, 0, 0});
  EXPECT_NEAR(env.state().y[kGripper], 0.1, 1e-12);
  (void)env.step(Actions{-1, 0, 0, 0, 0});
  EXPECT_EQ(env.state().y[kGripper], 0.0);  // Clipped to the track.
  (void)env.step(Actions{5.0, 0, 0, 0, 0});
  EXPECT_NEAR(env.state().y[kGripper], 0.2, 1e-12);  // Actions beyond [-1, 1] are clipped.
  (void)env.step(Actions{std::nan(""), 0, 0, 0, 0});
  EXPECT_NEAR(env.state().y[kGripper], 0.2, 1e-12);  // A NaN action does not move.
}

TEST(Environment, CooperationNeedsGHoldingAPlate) {
  // Plate at 0.05: G (at home, 0) and W1 (home, 0) are both within 0.1 from the start, but G is
  // gripping, so riveting starts only at the end of step 10.
  Environment env;
  env.reset(make_job({{0, 0.05}}));
  const Actions still{};
  for (int i = 0; i < 9; ++i) {
    (void)env.step(still);
    EXPECT_EQ(env.state().plates[0], PlateStatus::kPending);
  }
  (void)env.step(still);
  EXPECT_EQ(env.state().plates[0], PlateStatus::kInProgress);
  EXPECT_EQ(env.state().coop_welder, static_cast<int>(kW1));
  EXPECT_EQ(env.state().y[kGripper], 0.05);  // Both snapped to the plate.
  EXPECT_EQ(env.state().y[kW1], 0.05);
  // 20 halted steps (11..30); the plate is done at the end of step 30, G is then within 0.1 of home,
  // the last plate is done and everyone is home: the job ends at step 30 = LB = 10 + 20 + 0.
  for (int i = 0; i < 19; ++i) (void)env.step(still);
  EXPECT_FALSE(env.done());
  (void)env.step(still);
  EXPECT_TRUE(env.done());
  EXPECT_EQ(env.result().makespan_steps, 30);
  EXPECT_EQ(env.lower_bound(), 30);
  EXPECT_TRUE(env.result().success);
}

TEST(Environment, BothMustBeWithinTolerance) {
  Environment env;
  env.reset(make_job({{1, 1.0}}));
  const Actions still{};
  for (int i = 0; i < 10; ++i) (void)env.step(still);
  // G: 5 steps to 1.0. W3 is at 0.75 (0.25 short), outside the 0.1 tolerance.
  for (int i = 0; i < 5; ++i) (void)env.step(Actions{1, 0, 0, i < 3 ? 0.25 / 0.3 : 0.0, 0});
  ASSERT_NEAR(env.state().y[kGripper], 1.0, 1e-9);
  ASSERT_NEAR(env.state().y[kW3], 0.75, 1e-9);
  (void)env.step(still);
  EXPECT_EQ(env.state().gripper_phase, GripperPhase::kCarrying);  // G waits: no welder there.
  EXPECT_EQ(env.state().wait_steps, 2);                           // End of steps 15 and 16.
  // W3 at 0.75 moves 0.3 to 1.05 - within 0.1 - and both snap to 1.0.
  (void)env.step(Actions{0, 0, 0, 1, 0});
  EXPECT_EQ(env.state().gripper_phase, GripperPhase::kCooperating);
  EXPECT_EQ(env.state().y[kW3], 1.0);
  EXPECT_EQ(env.state().y[kGripper], 1.0);
  // A welder on the other side never cooperates: W1 was at home all along.
  EXPECT_EQ(env.state().coop_welder, static_cast<int>(kW3));
}

TEST(Environment, HaltedStepsAreMaskedAndIgnoreActions) {
  Environment env;
  env.reset(make_job({{0, 0.05}, {1, 4.0}}));
  const Actions push{1, 1, -1, 0, 0};
  for (int i = 0; i < 10; ++i) (void)env.step(Actions{0, 0, 0, 0, 0});
  ASSERT_EQ(env.state().gripper_phase, GripperPhase::kCooperating);
  for (int i = 0; i < 20; ++i) {
    const auto mask = env.active_mask();
    EXPECT_EQ(mask[kGripper], 0.0f);
    EXPECT_EQ(mask[kW1], 0.0f);
    EXPECT_EQ(mask[kW2], 1.0f);
    (void)env.step(push);
    if (env.state().gripper_phase == GripperPhase::kCooperating) {
      EXPECT_EQ(env.state().y[kGripper], 0.05);
      EXPECT_EQ(env.state().y[kW1], 0.05);
    }
  }
  EXPECT_EQ(env.state().plates[0], PlateStatus::kDone);
}

TEST(Environment, ReturnAndGripAfterEachPlate) {
  // Plate 0 at y = 1.25 on the left, served by W1 pre-positioned there; plate 1 at 7.9 on the right.
  Environment env;
  env.reset(make_job({{0, 1.25}, {1, 7.9}}));
  auto act = [&](double g) {
    const CellState& s = env.state();
    return Actions{g, std::clamp((1.25 - s.y[kW1]) / 0.3, -1.0, 1.0), 0, 0, 0};
  };
  for (int i = 0; i < 10; ++i) (void)env.step(act(0));
  // ceil((1.25 - 0.1) / 0.2) = 6 steps: at 1.2 after step 16, within 0.1 of 1.25.
  for (int i = 0; i < 6; ++i) (void)env.step(act(1));
  EXPECT_EQ(env.state().step, 16);
  EXPECT_EQ(env.state().gripper_phase, GripperPhase::kCooperating);
  for (int i = 0; i < 20; ++i) (void)env.step(act(1));
  EXPECT_EQ(env.state().step, 36);
  EXPECT_EQ(env.state().plates[0], PlateStatus::kDone);
  EXPECT_EQ(env.state().gripper_phase, GripperPhase::kReturning);
  EXPECT_EQ(env.active_mask()[kW1], 1.0f);  // The welder is free at once.
  // Return: 6 steps at full speed whatever the action; then 10 steps gripping.
  for (int i = 0; i < 5; ++i) (void)env.step(act(1));
  EXPECT_EQ(env.state().gripper_phase, GripperPhase::kReturning);
  EXPECT_NEAR(env.state().y[kGripper], 0.25, 1e-9);
  (void)env.step(act(1));
  EXPECT_EQ(env.state().step, 42);
  EXPECT_EQ(env.state().gripper_phase, GripperPhase::kGripping);
  EXPECT_EQ(env.state().y[kGripper], 0.0);  // Snapped home from 0.05.
  for (int i = 0; i < 10; ++i) {
    EXPECT_EQ(env.active_mask()[kGripper], 0.0f);
    (void)env.step(act(1));
  }
  EXPECT_EQ(env.state().gripper_phase, GripperPhase::kCarrying);
  EXPECT_EQ(env.state().step, 52);
}

TEST(Environment, OnePlateJobFinishesInExactlyLB) {
  // y = 1.25: LB = 10 + 20 + 2 * 6 = 42. W1 waits at the plate; G goes there at full speed.
  Environment env;
  const Job job = make_job({{0, 1.25}});
  ASSERT_EQ(lower_bound_steps(env.params(), job), 42);
  testing::ScriptedController c([](const CellParams&, const Job&, const CellState& s, Actions& a) {
    a = {1.0, std::clamp((1.25 - s.y[kW1]) / 0.3, -1.0, 1.0), 0, 0, 0};
  });
  const EpisodeResult r = run_episode(env, c, job);
  EXPECT_TRUE(r.success);
  EXPECT_EQ(r.makespan_steps, 42);
  EXPECT_DOUBLE_EQ(r.makespan_seconds, 4.2);
  EXPECT_EQ(r.lb_steps, 42);
  EXPECT_EQ(r.plates_done, 1);
  // W1 reaches 1.25 after 5 steps and waits there from step 4 (at 1.2, within 0.1) to step 16:
  // steps 4..15 count (at step 16 cooperation starts): 12 waiting steps. G never waits.
  EXPECT_EQ(r.wait_steps, 12);
}

TEST(Environment, FinalReturnWaitsForTheLastRobot) {
  // Same job, but W2 wandered down to 3.0 first. After the plate (step 36) everyone returns at full
  // speed: G needs 6 steps, W2 ceil((8 - 3 - 0.1) / 0.3) = 17: the job ends at 36 + 17 = 53.
  Environment env;
  const Job job = make_job({{0, 1.25}});
  testing::ScriptedController c([](const CellParams&, const Job&, const CellState& s, Actions& a) {
    a = {1.0, std::clamp((1.25 - s.y[kW1]) / 0.3, -1.0, 1.0), std::clamp((3.0 - s.y[kW2]) / 0.3, -1.0, 1.0),
         0, 0};
  });
  const EpisodeResult r = run_episode(env, c, job);
  EXPECT_TRUE(r.success);
  EXPECT_EQ(r.makespan_steps, 53);
}

TEST(Environment, FinalReturnIsMasked) {
  Environment env;
  env.reset(make_job({{0, 0.05}}));
  (void)env.step(Actions{0, 0, -1, 0, 0});  // W2 moves to 7.7.
  for (int i = 0; i < 29; ++i) (void)env.step(Actions{});
  ASSERT_EQ(env.state().gripper_phase, GripperPhase::kFinalReturn);
  EXPECT_EQ(env.active_mask(), (std::array<float, 5>{0, 0, 0, 0, 0}));
  (void)env.step(Actions{0, 0, -1, 0, 0});  // Ignored: W2 goes home, within 0.1 and snapped.
  EXPECT_TRUE(env.done());
  EXPECT_EQ(env.result().makespan_steps, 31);
  EXPECT_EQ(env.state().y[kW2], 8.0);
}

TEST(Environment, TrackMatesCloserThanSafeSeparationCollide) {
  // W1 up from 0 and W2 down from 8, 0.3 m each a step: separation 8 - 0.6 t; 1.4 m after step 11,
  // 0.8 m after step 12: a collision.
  Environment env(distance_terms_only());
  env.reset(make_job({{0, 4.0}}));
  StepResult last;
  for (int i = 0; i < 11; ++i) last = env.step(Actions{0, 1, -1, 0, 0});
  EXPECT_FALSE(env.done());
  EXPECT_NEAR(track_separation(env.state(), 0), 1.4, 1e-9);
  last = env.step(Actions{0, 1, -1, 0, 0});
  EXPECT_TRUE(env.done());
  EXPECT_TRUE(env.result().collision);
  EXPECT_FALSE(env.result().success);
  EXPECT_TRUE(last.done);
  // The collision penalty, 10, plus the rest of the episode's step and plate penalties,
  // (2500 - 12) * (0.1 + 0.01 * 1) = 273.68, plus this step's: the step (-0.1), the plate (-0.01) and the
  // shaping gamma * Phi' - Phi. G carries at 0, 4 m from the plate: 0.995 * -0.5 + 0.5 = 0.0025. The
  // serving welder (W1 and W2 are equally near) is 0.7 m from it before and 0.4 m after:
  // 0.995 * (-0.5 * 0.4 / 8) + 0.5 * 0.7 / 8 = 0.018875. Total -283.768625.
  EXPECT_NEAR(last.team_reward, -283.768625, 1e-9);
}

TEST(Environment, SeparationOfExactlySafeIsNoCollision) {
  CellState s;
  s.y = {0.0, 3.0, 4.0, 0.0, 8.0};
  EXPECT_FALSE(has_collision(CellParams{}, s));
  s.y[kW2] = 3.999;
  EXPECT_TRUE(has_collision(CellParams{}, s));
}

TEST(Shield, TheWelderThatCanServeGsPlateHasTheRightOfWay) {
  // G carries at 7.145, by the right beam's plate at 7.124, just past W3's reach (its track ends at
  // 7.0). W3, parked there, is nearer G, but only W4 may weld the plate: W4 coming down keeps its
  // motion and W3 gives way. With the right of way by distance to G, W4 was held at home, W3 stayed,
  // and a learned policy waited for the plate until the time-out.
  const CellParams p;
  const Job job = testing::make_job({{1, 7.124}});
  ASSERT_FALSE(welder_can_serve(p, kW3, job[0]));
  ASSERT_TRUE(welder_can_serve(p, kW4, job[0]));
  CellState s = initial_state(p, job);
  s.gripper_phase = GripperPhase::kCarrying;
  s.y = {7.145, 0.0, 8.0, 7.0, 8.0};
  Environment env(p);
  env.restore(job, s);
  // W3 steps aside, W4 follows a step behind (never in lockstep at d_safe) and reaches the plate.
  for (int i = 0; i < 10 && env.state().welder(kW4) != WelderPhase::kCooperating; ++i) {
    Actions a{0, 0, 0, 0, -1};
    EXPECT_TRUE(shield_actions(p, job, env.state(), a));
    (void)env.step(a);
    ASSERT_FALSE(env.state().collided);
  }
  EXPECT_EQ(env.state().welder(kW4), WelderPhase::kCooperating) << "W4 held off the plate";
  // Otherwise the welder nearer G keeps its motion, as before.
  const Job low = testing::make_job({{1, 2.2}});
  s = initial_state(p, low);
  s.gripper_phase = GripperPhase::kCarrying;
  s.y = {2.0, 0.0, 8.0, 2.5, 4.0};
  Actions a{0, 0, 0, 1, -1};
  (void)shield_actions(p, low, s, a);
  EXPECT_NEAR(a[kW3], 1.0, 1e-9);
  EXPECT_GT(a[kW4], -1.0) << "W4 gives way";
}

TEST(Environment, TimesOutAtTheStepLimit) {
  Environment env;
  testing::ScriptedController idle(
      [](const CellParams&, const Job&, const CellState&, Actions& a) { a.fill(0.0); });
  const EpisodeResult r = run_episode(env, idle, make_job({{0, 3.0}}));
  EXPECT_TRUE(r.timeout);
  EXPECT_FALSE(r.success);
  EXPECT_EQ(r.makespan_steps, 2500);
  // After the end, step() changes nothing.
  const StepResult after = env.step(Actions{1, 1, 1, 1, 1});
  EXPECT_TRUE(after.done);
  EXPECT_EQ(env.state().step, 2500);
}

TEST(Environment, TeamRewardOfTheFirstStep) {
  // One plate at y = 2.0 on the left. Step 1: G grips (not carrying: Phi_G = 0). The plate's serving
  // welder is W1, 2 m from it (W2 is 6 m): Phi_W1 = -0.5 * 2 / 8 = -0.125 before and after, so its
  // shaping is 0.995 * -0.125 + 0.125 = 0.000625: standing still is neither paid nor charged beyond
  // that, which the terminal potential takes back. Team: 0.000625 - 0.1 (step) - 0.01 (plate).
  Environment env(distance_terms_only());
  env.reset(make_job({{0, 2.0}}));
  EXPECT_NEAR(env.potential()[kW1], -0.125, 1e-12);
  const StepResult r = env.step(Actions{});
  EXPECT_NEAR(r.rewards[kGripper], 0.0, 1e-12);
  EXPECT_NEAR(r.rewards[kW1], 0.000625, 1e-12);
  EXPECT_NEAR(r.rewards[kW2], 0.0, 1e-12);
  EXPECT_NEAR(r.team_reward, 0.000625 - 0.11, 1e-12);
}

TEST(Environment, ShapedRewardsWhileCarrying) {
  // Plates at 2.0 (left) and 5.0 (right). After the grip G moves from 0 to 0.2 (step 11), towards its
  // nearest plate: Phi_G from -1.0 * 2 / 8 = -0.25 to -1.8 / 8 = -0.225, so 0.995 * -0.225 + 0.25 =
  // 0.026125. W1 (the left plate's server) moved up 0.3 a step, from 3.0 to 3.3, away from it:
  // Phi_W1 from -0.5 * 1.0 / 8 to -0.5 * 1.3 / 8: 0.995 * -0.08125 + 0.0625 = -0.01834375. The right
  // plate's server is W4 (3 m from it; W3 is 5 m): it stays, 0.995 * -0.1875 + 0.1875 = 0.0009375.
  Environment env(distance_terms_only());
  env.reset(make_job({{0, 2.0}, {1, 5.0}}));
  StepResult r;
  for (int i = 0; i < 10; ++i) r = env.step(Actions{0, 1, 0, 0, 0});
  r = env.step(Actions{1, 1, 0, 0, 0});
  EXPECT_NEAR(r.rewards[kGripper], 0.026125, 1e-12);
  EXPECT_NEAR(r.rewards[kW1], -0.01834375, 1e-12);
  EXPECT_NEAR(r.rewards[kW2], 0.0, 1e-12);
  EXPECT_NEAR(r.rewards[kW3], 0.0, 1e-12);
  EXPECT_NEAR(r.rewards[kW4], 0.0009375, 1e-12);
  // Team: sum - 0.1 - 0.01 * 2.
  EXPECT_NEAR(r.team_reward, 0.026125 - 0.01834375 + 0.0009375 - 0.12, 1e-12);
}

TEST(Environment, OnlyTheServingWelderIsPulledAndMatesAreNotPushed) {
  // The plate at 2.0 is W1's (2 m; W2 is 6 m away). W2 coming down towards W1 earns nothing either
  // way: there is no separation term (the shield keeps d_safe), and pulling both mates to one plate
  // would pull them into each other.
  Environment env(distance_terms_only());
  env.reset(make_job({{0, 2.0}}));
  StepResult r;
  for (int i = 0; i < 5; ++i) r = env.step(Actions{0, 0, -1, 0, 0});
  EXPECT_NEAR(env.state().y[kW2], 6.5, 1e-9);
  EXPECT_NEAR(r.rewards[kW2], 0.0, 1e-12);
  EXPECT_NEAR(env.potential()[kW2], 0.0, 1e-12);
  EXPECT_NEAR(env.potential()[kW1], -0.125, 1e-12);
}

TEST(Environment, TheArrivalWeightPaysForClosingTheTolerance) {
  // reward.arrival_weight 1 (the default): W1, 0.2 m below its plate at 2.0, has Phi = -0.5 * 0.2 / 8 - 1; half a
  // step (0.15 m) takes it within the 0.1 m tolerance, Phi = -0.5 * 0.05 / 8, and pays about 1 at once,
  // where the distance alone pays 0.009. G grips meanwhile (no target, Phi_G = 0, no arrival term).
  CellParams p;
  p.reward.arrival_weight = 1.0;
  Environment env(p);
  env.reset(make_job({{0, 2.0}}));
  for (int i = 0; i < 6; ++i) (void)env.step(Actions{0, 1, 0, 0, 0});
  ASSERT_NEAR(env.state().y[kW1], 1.8, 1e-9);
  EXPECT_NEAR(env.potential()[kW1], -0.5 * 0.2 / 8 - 1.0, 1e-12);
  EXPECT_NEAR(env.potential()[kGripper], 0.0, 1e-12);
  const StepResult r = env.step(Actions{0, 0.5, 0, 0, 0});
  EXPECT_NEAR(env.potential()[kW1], -0.5 * 0.05 / 8, 1e-12);
  EXPECT_NEAR(r.rewards[kW1], 0.995 * (-0.5 * 0.05 / 8) + 0.5 * 0.2 / 8 + 1.0, 1e-12);
  // A collision penalty too small for the larger shaping is a configuration error.
  p.reward.collision_penalty = 4.0;  // below 1 + 2 * 0.5 + 3 * 1
  EXPECT_THROW(p.validate(), ConfigError);
}

TEST(Environment, CooperationBonusWhileWelding) {
  Environment env;
  env.reset(make_job({{0, 0.05}}));
  StepResult r;
  for (int i = 0; i < 11; ++i) r = env.step(Actions{});
  // Step 11: welding at 0.05; no plate is pending, so every potential is 0 and W1 earns the bonus.
  EXPECT_NEAR(r.rewards[kW1], 0.05, 1e-12);
  EXPECT_NEAR(r.rewards[kW3], 0.0, 1e-12);
  EXPECT_NEAR(r.rewards[kGripper], 0.0, 1e-12);
  EXPECT_EQ(env.potential(), (std::array<double, kAgentCount>{}));
  EXPECT_NEAR(r.team_reward, 0.05 - 0.11, 1e-12);
}

TEST(Environment, ShapingTelescopes) {
  // Along an episode the discounted shaping sums to -Phi(start) + gamma^n Phi(end), whatever the
  // actions: here a wandering scheduler that times out, and the lowest-first rule, which finishes
  // (Phi(end) = 0).
  const Job job = make_job({{0, 2.0}, {1, 5.5}, {0, 6.4}});
  const double gamma = CellParams{}.reward.gamma;
  auto shaping_sum = [&](Controller& c, double& phi_start, double& phi_end, double& discount_end) {
    Environment env;
    env.reset(job);
    c.reset(env.params(), job, env.state());
    phi_start = 0.0;
    for (double p : env.potential()) phi_start += p;
    double sum = 0.0, discount = 1.0;
    Actions a{};
    while (!env.done()) {
      a.fill(0.0);
      c.decide(env.params(), job, env.state(), a);
      const StepResult r = env.step(a);
      double shaping = 0.0;
      for (std::size_t w = 0; w < kAgentCount; ++w) {
        shaping += r.rewards[w];
        if (w != kGripper && env.state().welder(w) == WelderPhase::kCooperating) shaping -= 0.05;
      }
      sum += discount * shaping;
      discount *= gamma;
    }
    phi_end = 0.0;
    for (double p : env.potential()) phi_end += p;
    discount_end = discount;
    return sum;
  };
  testing::ScriptedController wander([](const CellParams&, const Job&, const CellState& s, Actions& a) {
    a = {std::sin(0.05 * s.step), std::cos(0.03 * s.step), 0.0, -std::sin(0.02 * s.step), 0.0};
  });
  double start = 0, end = 0, discount = 0;
  double sum = shaping_sum(wander, start, end, discount);
  EXPECT_NEAR(sum, -start + discount * end, 1e-9);
  LowestFirstPolicy rule;
  sum = shaping_sum(rule, start, end, discount);
  EXPECT_EQ(end, 0.0);
  EXPECT_NEAR(sum, -start, 1e-9);
}

TEST(Environment, RestoreContinuesExactlyAsBefore) {
  const Job job = make_job({{0, 2.0}, {1, 5.5}, {0, 6.4}});
  Environment a;
  a.reset(job);
  Actions act{1, 0.5, -0.3, 0.4, -0.2};
  for (int i = 0; i < 40; ++i) (void)a.step(act);
  Environment b;
  b.restore(job, a.state());
  for (int i = 0; i < 100; ++i) {
    (void)a.step(act);
    (void)b.step(act);
  }
  EXPECT_EQ(a.state().y, b.state().y);
  EXPECT_EQ(a.state().step, b.state().step);
}

TEST(Environment, ResetRefusesABadJob) {
  Environment env;
  EXPECT_THROW(env.reset(make_job({{0, 9.0}})), std::invalid_argument);
  EXPECT_THROW(env.reset(Job{}), std::invalid_argument);
}

}  // namespace
}  // namespace hbeam::sim
