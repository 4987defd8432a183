#pragma once
/// @file The cell's rules as pure functions of parameters, job and state. The environment steps with
/// them and the daemon checks live arrivals and separations with the very same functions.

#include <cstddef>
#include <optional>

#include "hbeam/sim/cell_params.hpp"
#include "hbeam/sim/cell_state.hpp"
#include "hbeam/sim/job.hpp"

namespace hbeam::sim {

/// Slack for comparisons of accumulated positions (workcell.md: 1e-9).
inline constexpr double kTolerance = 1e-9;

/// A closed interval of y a base may occupy.
struct TrackRange {
  double min = 0.0;  ///< Lowest y.
  double max = 0.0;  ///< Highest y.
  /// True when y lies in the range (with kTolerance).
  [[nodiscard]] bool contains(double y) const noexcept {
    return y >= min - kTolerance && y <= max + kTolerance;
  }
};

/// The beam side (0 left, 1 right) of welder `agent` (1..4).
[[nodiscard]] constexpr int welder_side(std::size_t agent) noexcept {
  return agent <= kW2 ? 0 : 1;
}
/// True for the high welder of a track (W2, W4).
[[nodiscard]] constexpr bool is_high_welder(std::size_t agent) noexcept {
  return agent == kW2 || agent == kW4;
}
/// The other welder on the same track.
[[nodiscard]] constexpr std::size_t track_mate(std::size_t agent) noexcept {
  return is_high_welder(agent) ? agent - 1 : agent + 1;
}
/// The low welder of a side (W1 or W3).
[[nodiscard]] constexpr std::size_t low_welder(int side) noexcept {
  return side == 0 ? kW1 : kW3;
}

/// The range agent's base may occupy: G [0, L]; low welders [0, L - d_safe]; high [d_safe, L].
[[nodiscard]] TrackRange track_range(const CellParams& params, std::size_t agent) noexcept;
/// The agent's home: G's configured home, low welders 0, high welders L.
[[nodiscard]] double home_position(const CellParams& params, std::size_t agent) noexcept;
/// Base speed per step (v_max * dt) of the agent.
[[nodiscard]] double step_length(const CellParams& params, std::size_t agent) noexcept;

/// True when y is within the arrival tolerance of target.
[[nodiscard]] bool has_arrived(const CellParams& params, double y, double target) noexcept;
/// Steps at full speed to come within the arrival tolerance over `distance` (0 when already there).
[[nodiscard]] int steps_to_arrive(const CellParams& params, double distance, double step) noexcept;

/// True when welder `agent` may serve the plate: same side, and the plate's y is inside its range.
[[nodiscard]] bool welder_can_serve(const CellParams& params, std::size_t agent, const Plate& plate) noexcept;

/// Base separation of the two welders on a side.
[[nodiscard]] double track_separation(const CellState& state, int side) noexcept;
/// True when either track's welders are closer than d_safe.
[[nodiscard]] bool has_collision(const CellParams& params, const CellState& state) noexcept;

/// A plate G and a welder are both at, so riveting and welding may start.
struct Cooperation {
  int plate = -1;   ///< Plate index.
  int welder = -1;  ///< Agent index of the welder.
};

/// The cooperation rule: G carries a plate and G and a free, eligible welder on the plate's side are
/// both within the tolerance of a pending plate. The plate nearest G wins; ties go to the lower index.
[[nodiscard]] std::optional<Cooperation> find_cooperation(const CellParams& params, const Job& job,
                                                          const CellState& state) noexcept;

/// True when the policy decides the agent's motion this step (its action is not masked).
[[nodiscard]] bool is_active(const CellState& state, std::size_t agent) noexcept;

/// G's own work for one plate: grip + rivet + the trip there and back at full speed.
[[nodiscard]] int plate_lower_bound_steps(const CellParams& params, const Plate& plate) noexcept;
/// LB = sum over plates of (grip + rivet/weld + 2 * ceil((y - tol) / step)) steps.
[[nodiscard]] int lower_bound_steps(const CellParams& params, const Job& job) noexcept;
/// The lower bound over the plates still pending in a state.
[[nodiscard]] int remaining_lower_bound_steps(const CellParams& params, const Job& job,
                                              const CellState& state) noexcept;
/// Number of pending plates.
[[nodiscard]] int pending_plates(const Job& job, const CellState& state) noexcept;

/// The state at the start of a job: all robots home, G gripping its first plate.
[[nodiscard]] CellState initial_state(const CellParams& params, const Job& job) noexcept;

}  // namespace hbeam::sim
