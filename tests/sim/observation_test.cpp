#include "hbeam/sim/observation.hpp"

#include <gtest/gtest.h>

#include <vector>

#include "hbeam/sim/environment.hpp"
#include "scripted_controller.hpp"

namespace hbeam::sim {
namespace {

using testing::make_job;

std::vector<float> observe(const Job& job, const CellState& s, std::size_t agent) {
  std::vector<float> out(observation_size(agent), -99.0f);
  build_observation(CellParams{}, job, s, agent, out);
  return out;
}

TEST(Observation, SizesAreTheDocumentedLayout) {
  EXPECT_EQ(kGripperObservationSize, 40u);
  EXPECT_EQ(kWelderObservationSize, 54u);
  EXPECT_EQ(kGlobalStateSize, 83u);
}

TEST(Observation, GripperSeesItsStatusTheWeldersAndNearestPlates) {
  const Job job = make_job({{0, 2.0}, {1, 4.0}, {0, 6.0}});
  CellState s = initial_state(CellParams{}, job);
  s.gripper_phase = GripperPhase::kCarrying;
  s.y = {3.0, 1.0, 5.0, 0.0, 8.0};
  s.plates[0] = PlateStatus::kDone;
  const auto o = observe(job, s, kGripper);
  EXPECT_FLOAT_EQ(o[0], 3.0f / 8);
  EXPECT_EQ(o[1], 1.0f);  // Carrying.
  EXPECT_EQ(o[2], 0.0f);
  EXPECT_EQ(o[3], 0.0f);
  EXPECT_FLOAT_EQ(o[5], 1.0f / 8);
  EXPECT_FLOAT_EQ(o[6], 5.0f / 8);
  EXPECT_FLOAT_EQ(o[9], 2.0f / 32);  // Two plates pending.
  // Left beam: only plate 2 is pending, 3 m above G; then empty slots.
  EXPECT_FLOAT_EQ(o[10], 3.0f / 8);
  EXPECT_EQ(o[11], 1.0f);
  EXPECT_EQ(o[12], 0.0f);
  EXPECT_EQ(o[13], 0.0f);
  // Right beam: plate 1, 1 m above G.
  EXPECT_FLOAT_EQ(o[20], 1.0f / 8);
  EXPECT_EQ(o[21], 1.0f);
  // Reach: 3 m and 1 m are beyond one step of G (0.2 m), so full speed up; empty slots 0.
  EXPECT_EQ(o[30], 1.0f);
  EXPECT_EQ(o[31], 0.0f);
  EXPECT_EQ(o[35], 1.0f);
  for (float v : o) EXPECT_NE(v, -99.0f);  // Every slot written.
}

TEST(Observation, WelderSeesItsSideOnlyAndNotWhetherGHoldsAPlate) {
  const Job job = make_job({{0, 2.0}, {1, 4.0}, {0, 6.0}});
  CellState s = initial_state(CellParams{}, job);
  s.y = {0.0, 1.0, 5.0, 0.0, 8.0};
  s.gripper_phase = GripperPhase::kGripping;
  const auto gripping = observe(job, s, kW2);
  s.gripper_phase = GripperPhase::kCarrying;
  const auto carrying = observe(job, s, kW2);
  EXPECT_EQ(gripping, carrying);  // Partial observability: G's phase is hidden from welders.
  EXPECT_FLOAT_EQ(carrying[0], 5.0f / 8);
  EXPECT_FLOAT_EQ(carrying[3], 1.0f / 8);   // Mate W1.
  EXPECT_FLOAT_EQ(carrying[4], 0.0f);       // G.
  EXPECT_FLOAT_EQ(carrying[6], 2.0f / 32);  // Two plates on the left.
  // Lowest first: plate 0 (2.0: 3 m below W2, 2 m above G), then plate 2 (6.0).
  EXPECT_FLOAT_EQ(carrying[7], -3.0f / 8);
  EXPECT_FLOAT_EQ(carrying[8], 2.0f / 8);
  EXPECT_EQ(carrying[9], 1.0f);
  EXPECT_FLOAT_EQ(carrying[10], 1.0f / 8);
  EXPECT_FLOAT_EQ(carrying[11], 6.0f / 8);
  EXPECT_EQ(carrying[12], 1.0f);
  EXPECT_EQ(carrying[15], 0.0f);  // Third slot empty: plate 1 is on the right beam.
  // Identity one-hot: W2.
  EXPECT_EQ(carrying[25], 0.0f);
  EXPECT_EQ(carrying[26], 1.0f);
  EXPECT_EQ(carrying[27], 0.0f);
  // Reach: home (8.0) is 3 m up; plate 0 is 3 m down; its clear spot (3.0) 2 m down; empty slots 0.
  EXPECT_EQ(carrying[29], 1.0f);
  EXPECT_EQ(carrying[30], -1.0f);
  EXPECT_EQ(carrying[31], -1.0f);
  EXPECT_EQ(carrying[32], 1.0f);  // W2 can serve plate 0 at 2.0 m ...
  EXPECT_EQ(carrying[33], 1.0f);  // ... and so can its mate W1.
  EXPECT_EQ(carrying[38], 0.0f);  // Third slot empty.
  EXPECT_EQ(reach(CellParams{}, kW2, 0.15), 0.5f);  // Half of a welder's 0.3 m step.
}

TEST(Observation, WelderSeesWhichPlatesAreItsOwnToServe) {
  // 7.05 m is within 0.1 m of W1's highest y (7.0) but outside its range: only W2 may weld it.
  const Job job = make_job({{0, 7.05}});
  CellState s = initial_state(CellParams{}, job);
  s.y = {0.0, 7.0, 8.0, 0.0, 8.0};
  const auto low = observe(job, s, kW1);
  EXPECT_EQ(low[32], 0.0f);
  EXPECT_EQ(low[33], 1.0f);
  const auto high = observe(job, s, kW2);
  EXPECT_EQ(high[32], 1.0f);
  EXPECT_EQ(high[33], 0.0f);
}

TEST(Observation, GlobalStateSeesEverything) {
  const Job job = make_job({{0, 2.0}, {1, 4.0}, {0, 0.5}});
  Environment env;
  env.reset(job);
  std::vector<float> g(kGlobalStateSize, -99.0f);
  env.global_state(g);
  EXPECT_EQ(g[0], 0.0f);
  EXPECT_FLOAT_EQ(g[3], 8.0f / 8);  // W2 at home.
  EXPECT_EQ(g[6], 1.0f);            // Gripping.
  EXPECT_FLOAT_EQ(g[17], 3.0f / 32);
  // LB: (30 + 2*10) + (30 + 2*20) + (30 + 2*2) = 50 + 70 + 34 = 154.
  EXPECT_FLOAT_EQ(g[18], 154.0f / 2500);
  // Left plates sorted by y: 0.5 then 2.0.
  EXPECT_FLOAT_EQ(g[19], 0.5f / 8);
  EXPECT_FLOAT_EQ(g[21], 2.0f / 8);
  EXPECT_EQ(g[22], 1.0f);
  EXPECT_EQ(g[23], 0.0f);
  for (float v : g) EXPECT_NE(v, -99.0f);
}

}  // namespace
}  // namespace hbeam::sim
