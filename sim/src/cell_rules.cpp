#include "hbeam/sim/cell_rules.hpp"

#include <cmath>

namespace hbeam::sim {

TrackRange track_range(const CellParams& params, std::size_t agent) noexcept {
  if (agent == kGripper) return {0.0, params.beam_length};
  if (is_high_welder(agent)) return {params.safe_separation, params.beam_length};
  return {0.0, params.beam_length - params.safe_separation};
}

double home_position(const CellParams& params, std::size_t agent) noexcept {
  if (agent == kGripper) return params.gripper_home;
  return is_high_welder(agent) ? params.beam_length : 0.0;
}

double step_length(const CellParams& params, std::size_t agent) noexcept {
  return (agent == kGripper ? params.gripper_speed : params.welder_speed) * params.dt;
}

bool has_arrived(const CellParams& params, double y, double target) noexcept {
  return std::abs(y - target) <= params.arrival_tolerance + kTolerance;
}

int steps_to_arrive(const CellParams& params, double distance, double step) noexcept {
  const double remaining = std::abs(distance) - params.arrival_tolerance;
  if (remaining <= kTolerance) return 0;
  return static_cast<int>(std::ceil(remaining / step - kTolerance));
}

bool welder_can_serve(const CellParams& params, std::size_t agent, const Plate& plate) noexcept {
  return plate.side == welder_side(agent) && track_range(params, agent).contains(plate.y);
}

double track_separation(const CellState& state, int side) noexcept {
  const std::size_t low = low_welder(side);
  return state.y[low + 1] - state.y[low];
}

bool has_collision(const CellParams& params, const CellState& state) noexcept {
  return track_separation(state, 0) < params.safe_separation - kTolerance ||
         track_separation(state, 1) < params.safe_separation - kTolerance;
}

std::optional<Cooperation> find_cooperation(const CellParams& params, const Job& job,
                                            const CellState& state) noexcept {
  if (state.gripper_phase != GripperPhase::kCarrying) return std::nullopt;
  std::optional<Cooperation> best;
  double best_distance = 0.0;
  for (std::size_t i = 0; i < job.size(); ++i) {
    if (state.plates[i] != PlateStatus::kPending) continue;
    const Plate& plate = job[i];
    const double distance = std::abs(state.y[kGripper] - plate.y);
    if (!has_arrived(params, state.y[kGripper], plate.y)) continue;
    if (best && distance >= best_distance) continue;
    const std::size_t low = low_welder(plate.side);
    for (std::size_t w = low; w <= low + 1; ++w) {
      if (state.welder(w) != WelderPhase::kFree || !welder_can_serve(params, w, plate)) continue;
      if (!has_arrived(params, state.y[w], plate.y)) continue;
      best = Cooperation{static_cast<int>(i), static_cast<int>(w)};
      best_distance = distance;
      break;
    }
  }
  return best;
}

bool is_active(const CellState& state, std::size_t agent) noexcept {
  if (state.done) return false;
  if (agent == kGripper) return state.gripper_phase == GripperPhase::kCarrying;
  return state.welder(agent) == WelderPhase::kFree;
}

int plate_lower_bound_steps(const CellParams& params, const Plate& plate) noexcept {
  const int trip = steps_to_arrive(params, plate.y - params.gripper_home, step_length(params, kGripper));
  return params.grip_steps + params.rivet_weld_steps + 2 * trip;
}

int lower_bound_steps(const CellParams& params, const Job& job) noexcept {
  int total = 0;
  for (const Plate& plate : job.plates()) total += plate_lower_bound_steps(params, plate);
  return total;
}

int remaining_lower_bound_steps(const CellParams& params, const Job& job, const CellState& state) noexcept {
  int total = 0;
  for (std::size_t i = 0; i < job.size(); ++i) {
    if (state.plates[i] == PlateStatus::kPending) total += plate_lower_bound_steps(params, job[i]);
  }
  return total;
}

int pending_plates(const Job& job, const CellState& state) noexcept {
  int count = 0;
  for (std::size_t i = 0; i < job.size(); ++i) count += state.plates[i] == PlateStatus::kPending ? 1 : 0;
  return count;
}

CellState initial_state(const CellParams& params, const Job& job) noexcept {
  CellState state;
  for (std::size_t a = 0; a < kAgentCount; ++a) state.y[a] = home_position(params, a);
  state.gripper_phase = GripperPhase::kGripping;
  state.welder_phase.fill(WelderPhase::kFree);
  for (std::size_t i = 0; i < kMaxPlates; ++i)
    state.plates[i] = i < job.size() ? PlateStatus::kPending : PlateStatus::kDone;
  return state;
}

}  // namespace hbeam::sim
