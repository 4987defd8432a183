#pragma once
/// @file The cell's state at one timestep: plain data, trivially copyable, so the environment, the
/// daemon's live view and lookahead copies all share it.

#include <array>
#include <cstddef>
#include <cstdint>

#include "hbeam/sim/cell_params.hpp"

namespace hbeam::sim {

/// Number of agents: G and the four welders.
inline constexpr std::size_t kAgentCount = 5;
/// Number of welders.
inline constexpr std::size_t kWelderCount = 4;

/// Agent indices. W1/W2 are the low/high welders of the left track, W3/W4 of the right track.
enum AgentIndex : std::size_t { kGripper = 0, kW1 = 1, kW2 = 2, kW3 = 3, kW4 = 4 };

/// One action per agent, each in [-1, 1]: the fraction of v_max * dt to move along y.
using Actions = std::array<double, kAgentCount>;

/// G's production cycle. Gripping -> Carrying -> Cooperating -> Returning -> Gripping ...;
/// after the last plate Cooperating -> FinalReturn -> Done.
enum class GripperPhase : std::uint8_t {
  kGripping,     ///< At home, gripping a plate (environment-driven).
  kCarrying,     ///< Holding a plate; the policy moves G.
  kCooperating,  ///< Halted at a plate, riveting (environment-driven).
  kReturning,    ///< Going home at full speed (environment-driven).
  kFinalReturn,  ///< All plates done; going home (environment-driven).
  kDone,         ///< Episode over.
};

/// A welder's phase: free (policy-driven) except while welding and during the final return.
enum class WelderPhase : std::uint8_t {
  kFree,         ///< The policy moves the welder.
  kCooperating,  ///< Halted at a plate, welding (environment-driven).
  kFinalReturn,  ///< All plates done; going home (environment-driven).
  kDone,         ///< Episode over.
};

/// A plate's progress.
enum class PlateStatus : std::uint8_t { kPending, kInProgress, kDone };

/// Everything that changes during an episode.
struct CellState {
  int step = 0;                                          ///< Timesteps taken so far.
  std::array<double, kAgentCount> y{};                   ///< Base positions, indexed by AgentIndex.
  GripperPhase gripper_phase = GripperPhase::kGripping;  ///< G's phase.
  int phase_steps = 0;                                   ///< Steps spent in G's current timed phase.
  std::array<WelderPhase, kWelderCount> welder_phase{};  ///< Welder phases, W1..W4.
  int coop_plate = -1;                                   ///< Plate being riveted and welded, or -1.
  int coop_welder = -1;                                  ///< Agent index of the welding welder, or -1.
  std::array<PlateStatus, kMaxPlates> plates{};          ///< Plate progress, indexed like the job.
  int plates_done = 0;                                   ///< Plates finished.
  int wait_steps = 0;                                    ///< Robot waiting time so far (spec definition).
  bool collided = false;                                 ///< A collision ended the episode.
  bool timed_out = false;                                ///< The step limit ended the episode.
  bool done = false;                                     ///< The episode is over.

  /// The welder phase of agent index `agent` (1..4).
  [[nodiscard]] WelderPhase welder(std::size_t agent) const noexcept { return welder_phase[agent - 1]; }
};

}  // namespace hbeam::sim
