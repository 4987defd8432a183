#pragma once
/// @file Observation layouts: each agent's partial local view and the critic's global state.
/// The daemon builds its live observations with these very functions.

#include <cstddef>
#include <span>

#include "hbeam/sim/cell_params.hpp"
#include "hbeam/sim/cell_state.hpp"
#include "hbeam/sim/job.hpp"

namespace hbeam::sim {

/// Version of the layouts below; a model file records the version it was trained on.
inline constexpr int kObservationLayoutVersion = 2;

/// Nearest pending plates G sees per beam.
inline constexpr std::size_t kGripperPlateSlots = 5;
/// Lowest pending plates a welder sees on its own beam.
inline constexpr std::size_t kWelderPlateSlots = 6;
/// Pending plates per beam in the global state, sorted by y.
inline constexpr std::size_t kGlobalPlateSlots = 16;

/// G: own y, carrying, cooperating, returning-or-gripping, phase progress, the four welders' y,
/// pending count, per beam the nearest pending plates as (offset from G, present), then the same
/// plates' reach (the action that covers the offset in one step, clipped to [-1, 1]).
inline constexpr std::size_t kGripperObservationSize = 10 + 3 * 2 * kGripperPlateSlots;
/// Welder: own y, cooperating, progress, mate's y, G's y, G's offset, pending on own beam, the lowest
/// pending plates on own beam as (offset from self, offset from G, present), identity one-hot, then
/// the reach of home and, per plate slot, the reach of the plate, the reach of the spot d_safe off it
/// on the welder's own side (where it stands clear of its mate serving that plate), and whether the
/// welder and its mate can serve the plate (a plate within 0.1 m past a welder's range looks reached
/// but is not its own to weld).
/// It does not see whether G holds a plate: that is for the recurrent network to infer.
inline constexpr std::size_t kWelderObservationSize = 7 + 3 * kWelderPlateSlots + kWelderCount + 1 +
                                                      4 * kWelderPlateSlots;
/// Critic: step, all y, G's phase one-hot and progress, welders cooperating, pending count, remaining
/// LB, and per beam the pending plates sorted by y as (y, present).
inline constexpr std::size_t kGlobalStateSize = 19 + 2 * 2 * kGlobalPlateSlots;

/// The action that moves agent by distance in one step, clipped to [-1, 1]: the "reach" features,
/// which give the networks a target's steering action without learning a steep function of an offset.
[[nodiscard]] float reach(const CellParams& params, std::size_t agent, double distance) noexcept;

/// Size of agent's local observation.
[[nodiscard]] constexpr std::size_t observation_size(std::size_t agent) noexcept {
  return agent == kGripper ? kGripperObservationSize : kWelderObservationSize;
}

/// Writes agent's local observation into out (exactly observation_size(agent) floats).
void build_observation(const CellParams& params, const Job& job, const CellState& state, std::size_t agent,
                       std::span<float> out) noexcept;

/// Writes the critic's global state into out (exactly kGlobalStateSize floats).
void build_global_state(const CellParams& params, const Job& job, const CellState& state,
                        std::span<float> out) noexcept;

}  // namespace hbeam::sim
