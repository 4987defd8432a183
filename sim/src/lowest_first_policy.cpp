#include "hbeam/sim/lowest_first_policy.hpp"

#include <algorithm>
#include <cmath>

#include "hbeam/sim/cell_rules.hpp"

namespace hbeam::sim {

void LowestFirstPolicy::reset(const CellParams&, const Job&, const CellState&) {}

double lowest_first_welder_target(const CellParams& params, const Job& job, const CellState& state,
                                  std::size_t agent) noexcept {
  const int side = welder_side(agent);
  const std::size_t low = low_welder(side);
  int lowest = -1;
  for (std::size_t i = 0; i < job.size(); ++i) {
    if (state.plates[i] != PlateStatus::kPending || job[i].side != side) continue;
    if (lowest < 0 || job[i].y < job[static_cast<std::size_t>(lowest)].y) lowest = static_cast<int>(i);
  }
  const TrackRange range = track_range(params, agent);
  if (lowest < 0) return home_position(params, agent);
  const Plate& plate = job[static_cast<std::size_t>(lowest)];
  // The low welder serves the beam unless the plate is out of its reach.
  const std::size_t server = welder_can_serve(params, low, plate) ? low : low + 1;
  if (agent == server) return std::clamp(plate.y, range.min, range.max);
  // The other welder keeps clear: the high one at home, the low one d_safe below the plate.
  if (is_high_welder(agent)) return home_position(params, agent);
  return std::clamp(std::min(state.y[agent], plate.y - params.safe_separation), range.min, range.max);
}

void LowestFirstPolicy::decide(const CellParams& params, const Job& job, const CellState& state,
                               Actions& actions) noexcept {
  actions.fill(0.0);
  const double g = state.y[kGripper];
  int target = -1;
  for (std::size_t i = 0; i < job.size(); ++i) {
    if (state.plates[i] != PlateStatus::kPending) continue;
    if (target < 0 || std::abs(job[i].y - g) < std::abs(job[static_cast<std::size_t>(target)].y - g))
      target = static_cast<int>(i);
  }
  if (target >= 0 && state.gripper_phase == GripperPhase::kCarrying)
    actions[kGripper] = action_towards(params, kGripper, g, job[static_cast<std::size_t>(target)].y);
  for (std::size_t w = kW1; w <= kW4; ++w) {
    if (!is_active(state, w)) continue;
    actions[w] = action_towards(params, w, state.y[w], lowest_first_welder_target(params, job, state, w));
  }
  (void)shield_actions(params, job, state, actions);
}

}  // namespace hbeam::sim
