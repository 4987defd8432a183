#include "hbeam/sim/observation.hpp"

#include <algorithm>
#include <array>
#include <cmath>

#include "hbeam/sim/cell_rules.hpp"

namespace hbeam::sim {
namespace {

float f(double value) noexcept {
  return static_cast<float>(value);
}

// Pending plates of one side, nearest `origin` first (ties: lower index), at most kMaxPlates.
struct PlateList {
  std::array<std::size_t, kMaxPlates> index{};
  std::size_t count = 0;
};

PlateList pending_on_side(const Job& job, const CellState& state, int side) noexcept {
  PlateList list;
  for (std::size_t i = 0; i < job.size(); ++i) {
    if (state.plates[i] == PlateStatus::kPending && job[i].side == side) list.index[list.count++] = i;
  }
  return list;
}

// A stable insertion sort: the lists are short, and std::stable_sort may allocate.
template <typename Less>
void sort_plates(std::size_t* first, std::size_t count, Less less) noexcept {
  for (std::size_t i = 1; i < count; ++i) {
    const std::size_t value = first[i];
    std::size_t j = i;
    for (; j > 0 && less(value, first[j - 1]); --j) first[j] = first[j - 1];
    first[j] = value;
  }
}

void sort_by_distance(PlateList& list, const Job& job, double origin) noexcept {
  sort_plates(list.index.data(), list.count, [&](std::size_t a, std::size_t b) {
    return std::abs(job[a].y - origin) < std::abs(job[b].y - origin);
  });
}

float phase_progress(const CellParams& params, const CellState& state) noexcept {
  switch (state.gripper_phase) {
    case GripperPhase::kGripping:
      return f(static_cast<double>(state.phase_steps) / params.grip_steps);
    case GripperPhase::kCooperating:
      return f(static_cast<double>(state.phase_steps) / params.rivet_weld_steps);
    default:
      return 0.0f;
  }
}

}  // namespace

float reach(const CellParams& params, std::size_t agent, double distance) noexcept {
  return f(std::clamp(distance / step_length(params, agent), -1.0, 1.0));
}

namespace {

void gripper_observation(const CellParams& params, const Job& job, const CellState& state,
                         std::span<float> out) noexcept {
  const double inv_l = 1.0 / params.beam_length;
  const double g = state.y[kGripper];
  std::size_t k = 0;
  out[k++] = f(g * inv_l);
  out[k++] = state.gripper_phase == GripperPhase::kCarrying ? 1.0f : 0.0f;
  out[k++] = state.gripper_phase == GripperPhase::kCooperating ? 1.0f : 0.0f;
  out[k++] =
      (state.gripper_phase == GripperPhase::kReturning || state.gripper_phase == GripperPhase::kGripping)
          ? 1.0f
          : 0.0f;
  out[k++] = phase_progress(params, state);
  for (std::size_t w = kW1; w <= kW4; ++w) out[k++] = f(state.y[w] * inv_l);
  out[k++] = f(pending_plates(job, state) / static_cast<double>(kMaxPlates));
  for (int side = 0; side < 2; ++side) {
    PlateList list = pending_on_side(job, state, side);
    sort_by_distance(list, job, g);
    for (std::size_t s = 0; s < kGripperPlateSlots; ++s) {
      const bool present = s < list.count;
      out[k++] = present ? f((job[list.index[s]].y - g) * inv_l) : 0.0f;
      out[k++] = present ? 1.0f : 0.0f;
    }
  }
  for (int side = 0; side < 2; ++side) {
    PlateList list = pending_on_side(job, state, side);
    sort_by_distance(list, job, g);
    for (std::size_t s = 0; s < kGripperPlateSlots; ++s)
      out[k++] = s < list.count ? reach(params, kGripper, job[list.index[s]].y - g) : 0.0f;
  }
}

void welder_observation(const CellParams& params, const Job& job, const CellState& state, std::size_t agent,
                        std::span<float> out) noexcept {
  const double inv_l = 1.0 / params.beam_length;
  const double y = state.y[agent];
  const double g = state.y[kGripper];
  const bool welding = state.welder(agent) == WelderPhase::kCooperating;
  const int side = welder_side(agent);
  PlateList list = pending_on_side(job, state, side);
  // Lowest first: G serves a beam from its home end, so the lowest plates are the next ones.
  sort_plates(list.index.data(), list.count,
              [&](std::size_t a, std::size_t b) { return job[a].y < job[b].y; });
  std::size_t k = 0;
  out[k++] = f(y * inv_l);
  out[k++] = welding ? 1.0f : 0.0f;
  out[k++] = welding ? phase_progress(params, state) : 0.0f;
  out[k++] = f(state.y[track_mate(agent)] * inv_l);
  out[k++] = f(g * inv_l);
  out[k++] = f((g - y) * inv_l);
  out[k++] = f(static_cast<double>(list.count) / static_cast<double>(kMaxPlates));
  for (std::size_t s = 0; s < kWelderPlateSlots; ++s) {
    const bool present = s < list.count;
    const double plate_y = present ? job[list.index[s]].y : 0.0;
    out[k++] = present ? f((plate_y - y) * inv_l) : 0.0f;
    out[k++] = present ? f((plate_y - g) * inv_l) : 0.0f;
    out[k++] = present ? 1.0f : 0.0f;
  }
  for (std::size_t w = kW1; w <= kW4; ++w) out[k++] = w == agent ? 1.0f : 0.0f;
  out[k++] = reach(params, agent, home_position(params, agent) - y);
  const double clear = is_high_welder(agent) ? params.safe_separation : -params.safe_separation;
  for (std::size_t s = 0; s < kWelderPlateSlots; ++s) {
    const bool present = s < list.count;
    const double plate_y = present ? job[list.index[s]].y : 0.0;
    out[k++] = present ? reach(params, agent, plate_y - y) : 0.0f;
    out[k++] = present ? reach(params, agent, plate_y + clear - y) : 0.0f;
    out[k++] = present && welder_can_serve(params, agent, job[list.index[s]]) ? 1.0f : 0.0f;
    out[k++] = present && welder_can_serve(params, track_mate(agent), job[list.index[s]]) ? 1.0f : 0.0f;
  }
}

}  // namespace

void build_observation(const CellParams& params, const Job& job, const CellState& state, std::size_t agent,
                       std::span<float> out) noexcept {
  if (agent == kGripper) {
    gripper_observation(params, job, state, out);
  } else {
    welder_observation(params, job, state, agent, out);
  }
}

void build_global_state(const CellParams& params, const Job& job, const CellState& state,
                        std::span<float> out) noexcept {
  const double inv_l = 1.0 / params.beam_length;
  std::size_t k = 0;
  out[k++] = f(static_cast<double>(state.step) / params.max_steps);
  for (std::size_t a = 0; a < kAgentCount; ++a) out[k++] = f(state.y[a] * inv_l);
  for (int phase = 0; phase < 6; ++phase)
    out[k++] = static_cast<int>(state.gripper_phase) == phase ? 1.0f : 0.0f;
  out[k++] = phase_progress(params, state);
  for (std::size_t w = kW1; w <= kW4; ++w)
    out[k++] = state.welder(w) == WelderPhase::kCooperating ? 1.0f : 0.0f;
  out[k++] = f(pending_plates(job, state) / static_cast<double>(kMaxPlates));
  out[k++] = f(remaining_lower_bound_steps(params, job, state) / static_cast<double>(params.max_steps));
  for (int side = 0; side < 2; ++side) {
    PlateList list = pending_on_side(job, state, side);
    // Keep the plates nearest G when a beam has more than the slots, then list them by y.
    sort_by_distance(list, job, state.y[kGripper]);
    const std::size_t shown = std::min(list.count, kGlobalPlateSlots);
    sort_plates(list.index.data(), shown, [&](std::size_t a, std::size_t b) { return job[a].y < job[b].y; });
    for (std::size_t s = 0; s < kGlobalPlateSlots; ++s) {
      const bool present = s < shown;
      out[k++] = present ? f(job[list.index[s]].y * inv_l) : 0.0f;
      out[k++] = present ? 1.0f : 0.0f;
    }
  }
}

}  // namespace hbeam::sim
