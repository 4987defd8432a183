#pragma once
/// @file The cell's safety checks on what the stations report and on the moves about to be sent: a
/// station in FAULT, a measured track separation under d_safe, and the transit envelope of two mates
/// moving on their own clocks. It does no I/O: it names the violation or trims the moves, and the
/// caller stops the cell or sends what is left. Every rule is sim's own (cell_rules.hpp).

#include <array>
#include <cstddef>
#include <optional>
#include <string>

#include "hbeam/protocol/messages.hpp"
#include "hbeam/sim/cell_params.hpp"
#include "hbeam/sim/cell_state.hpp"

namespace hbeam::daemon {

/// What the checks found that must stop the cell.
struct SafetyViolation {
  std::string code;     ///< fault code: "station_fault" or "separation"
  std::string message;  ///< what, naming the station or the track
};

/// Moves of one control step, one optional target per station (G, W1..W4).
using MoveTargets = std::array<std::optional<double>, sim::kAgentCount>;

/// What the transit check did to a step's moves.
struct TransitCheck {
  int holds = 0;  ///< tracks on which a move was held for the step
  std::array<bool, sim::kAgentCount> stop{};  ///< welders to stop now (their envelope collides even unmoved)
};

/// The checks, for one cell's parameters and station names.
class SafetyGuard {
 public:
  /// Checks against params; names are the stations' (G, W1..W4) for the messages.
  SafetyGuard(const sim::CellParams& params, const std::array<std::string, sim::kAgentCount>& names);

  /// The first violation among the stations read this step (read[i]: live[i] is this step's): a
  /// station in FAULT, then a track whose two welders are measured under d_safe apart.
  [[nodiscard]] std::optional<SafetyViolation> check_reads(const std::array<protocol::StateReply, sim::kAgentCount>& live,
                                                           const std::array<bool, sim::kAgentCount>& read) const;

  /// In transit the two mates of a track move on their own clocks: one may finish its step before
  /// the other starts. For each track the worst case (each welder anywhere between where it is, its
  /// target and the new target) is checked with sim's collision rule; a welder that moves towards its
  /// mate is held for the step while it could come under d_safe on the way, and when even holding
  /// both does not clear it, both are to be stopped.
  [[nodiscard]] TransitCheck hold_in_transit(const std::array<protocol::StateReply, sim::kAgentCount>& live,
                                             MoveTargets& targets) const;

 private:
  sim::CellParams params_;
  std::array<std::string, sim::kAgentCount> names_;
};

}  // namespace hbeam::daemon
