#include "hbeam/sim/fixed_policy.hpp"

#include <cmath>

#include "hbeam/sim/cell_rules.hpp"

namespace hbeam::sim {

void FixedPolicy::reset(const CellParams&, const Job&, const CellState&) {
  target_plate_ = -1;
  called_welder_ = -1;
}

void FixedPolicy::decide(const CellParams& params, const Job& job, const CellState& state,
                         Actions& actions) noexcept {
  actions.fill(0.0);
  const bool target_pending =
      target_plate_ >= 0 && state.plates[static_cast<std::size_t>(target_plate_)] == PlateStatus::kPending;
  if (state.gripper_phase != GripperPhase::kCarrying || !target_pending) {
    called_welder_ = -1;
    target_plate_ = -1;
  }
  if (state.gripper_phase != GripperPhase::kCarrying) return;

  const double g = state.y[kGripper];
  if (target_plate_ < 0) {
    double best = 0.0;
    for (std::size_t i = 0; i < job.size(); ++i) {
      if (state.plates[i] != PlateStatus::kPending) continue;
      const double distance = std::abs(job[i].y - g);
      if (target_plate_ < 0 || distance < best) {
        target_plate_ = static_cast<int>(i);
        best = distance;
      }
    }
    if (target_plate_ < 0) return;
  }
  const Plate& plate = job[static_cast<std::size_t>(target_plate_)];
  actions[kGripper] = action_towards(params, kGripper, g, plate.y);

  std::array<std::size_t, 2> priority{kW1, kW3};
  // Only once G is there does it call the nearest free welder that can serve the plate.
  if (called_welder_ < 0 && has_arrived(params, g, plate.y)) {
    const std::size_t low = low_welder(plate.side);
    double best = 0.0;
    for (std::size_t w = low; w <= low + 1; ++w) {
      if (state.welder(w) != WelderPhase::kFree || !welder_can_serve(params, w, plate)) continue;
      const double distance = std::abs(state.y[w] - plate.y);
      if (called_welder_ < 0 || distance < best) {
        called_welder_ = static_cast<int>(w);
        best = distance;
      }
    }
  }
  if (called_welder_ >= 0) {
    const auto w = static_cast<std::size_t>(called_welder_);
    const std::size_t mate = track_mate(w);
    actions[w] = action_towards(params, w, state.y[w], plate.y);
    // The mate yields to d_safe from the plate when it is in the way.
    const double yield_to =
        is_high_welder(mate) ? plate.y + params.safe_separation : plate.y - params.safe_separation;
    const bool in_way = is_high_welder(mate) ? state.y[mate] < yield_to : state.y[mate] > yield_to;
    if (in_way) actions[mate] = action_towards(params, mate, state.y[mate], yield_to);
    priority[static_cast<std::size_t>(plate.side)] = w;
  }
  // Also when no welder is called: G's arrival may snap an idle welder towards its mate.
  (void)keep_track_separation(params, job, state, actions, priority);
}

}  // namespace hbeam::sim
