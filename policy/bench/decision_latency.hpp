#pragma once

// Decision-latency measurement of ActorRuntime: one decision = one act() per agent (for the
// cell: the gripper G plus the four welders). Timing uses std::chrono::steady_clock per
// decision; results are percentiles over the measured decisions.

#include <cstdint>
#include <span>
#include <vector>

#include "hbeam/policy/actor_runtime.hpp"
#include "hbeam/policy/model_file.hpp"

namespace hbeam::policy::bench {

/// Percentiles of one measurement, in microseconds.
struct LatencyReport {
  double p50_us = 0.0;   ///< median
  double p99_us = 0.0;   ///< 99th percentile
  double max_us = 0.0;   ///< worst decision
  double mean_us = 0.0;  ///< mean
  std::size_t decisions = 0;  ///< measured decisions
  std::size_t failures = 0;   ///< act() calls that did not return ok
};

/// The cell's shape with random weights and input statistics: actor "gripper" and actor
/// "welder", MLP 64-64 with LayerNorm, GRU 64 (or MLP if !recurrent), plus a critic on the
/// concatenated observations with 5 values.
[[nodiscard]] Model make_cell_model(Index gripper_obs, Index welder_obs, Index action_dim,
                                    bool recurrent, std::uint64_t seed);

/// Runs `warmup` unmeasured then `decisions` measured decisions; each decision calls act()
/// for agents[i] with observations[i], in order.
[[nodiscard]] LatencyReport measure_decision_latency(ActorRuntime& runtime,
                                                     std::span<const AgentId> agents,
                                                     std::span<const std::vector<float>> observations,
                                                     std::size_t decisions, std::size_t warmup);

}  // namespace hbeam::policy::bench
