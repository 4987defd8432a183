#pragma once
/// @file The cell's counters and its recent step latencies, as the metrics reply and /metrics show them.

#include <cstdint>
#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <string>

#include "hbeam/daemon/latency_ring.hpp"

namespace hbeam::daemon {

/// Counts since the daemon started; the field names are the metrics reply's.
struct CellCounters {
  std::uint64_t loop_steps = 0;          ///< control steps run (cell time = steps * dt)
  std::uint64_t overruns = 0;            ///< ticks that found the last step's reads still in flight
  std::uint64_t late_periods = 0;        ///< whole step periods lost because a tick started late
  std::uint64_t transit_holds = 0;       ///< moves held by the guard's transit envelope
  std::uint64_t watchdog_recoveries = 0; ///< stations enabled again after their watchdog tripped
  std::uint64_t refused_commands = 0;    ///< moves and programs a station refused
  std::uint64_t moves_sent = 0;          ///< move base requests sent
  std::uint64_t plates_completed = 0;    ///< plates confirmed done
  std::uint64_t jobs_completed = 0;      ///< jobs done
  std::uint64_t faults_latched = 0;      ///< faults latched
  std::uint64_t held_steps = 0;          ///< steps the policy's agents waited for a trailing station
  std::uint64_t plan_waits = 0;          ///< steps the plan waited for a station that matched none of its states
  std::uint64_t catch_up_steps = 0;      ///< plan steps taken for station steps that passed without a tick
  std::uint64_t resyncs = 0;             ///< plans re-based on the stations after a wait
  std::map<std::string, std::uint64_t, std::less<>> faults_by_kind;  ///< faults latched by code

  /// The counters as a JSON object (faults_by_kind nested).
  [[nodiscard]] nlohmann::json to_json() const;
};

/// The last steps' latencies: the five reads, the decision with its dispatch, and the whole step.
struct StepLatencies {
  static constexpr std::size_t kSteps = 2048;  ///< steps each ring holds
  LatencyRing read_five{kSteps};  ///< first read sent to last answered
  LatencyRing decide{kSteps};     ///< production cycle, policy, shield and dispatch
  LatencyRing step{kSteps};       ///< first read sent to last command queued

  /// {"read_five", "decide", "step"}, each {"count", "p50_us", "p99_us", "max_us"} ({"count": 0} when empty).
  [[nodiscard]] nlohmann::json to_json() const;
};

}  // namespace hbeam::daemon
