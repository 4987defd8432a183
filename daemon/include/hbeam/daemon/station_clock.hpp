#pragma once
/// @file The job's clock on the live cell, without I/O: the fastest station's steps, counted from a
/// base taken whenever the plan did not step in the tick before (a start, a resume, a wait for a
/// station, a station held in SAFE). So a late tick neither slows the plan nor lets a running program
/// get ahead of it, and cell time runs on through ticks the plan does not step.
///
/// Lifecycle, one per cell: restart() when a plan starts or a stopped job goes on -> step_tick() in
/// every tick the plan steps, interrupt() in every tick it does not -> job_step_now() for the cell
/// time of a tick without a step.

#include <array>
#include <cstdint>
#include <optional>

#include "hbeam/sim/cell_state.hpp"

namespace hbeam::daemon {

/// Each station's time (us) at the last read, indexed like sim::AgentIndex.
using StationTimes = std::array<std::uint64_t, sim::kAgentCount>;

/// Station steps as the job counts them.
class StationClock {
 public:
  /// A clock of steps of dt_s seconds of station time (> 0; throws std::invalid_argument otherwise).
  explicit StationClock(double dt_s);

  /// The plan did not step this tick: the next step_tick() takes a new base.
  void interrupt() noexcept { stepped_ = false; }
  /// A plan starts, or a stopped job goes on: the next base starts from the job's own step (the
  /// stop's time is downtime, counted apart; a new plan must not count the last job's steps).
  void restart() noexcept {
    stepped_ = false;
    counts_ = false;
  }
  /// A tick in which the plan steps, the stations at times: their steps since the base. A new base is
  /// taken first when the last tick did not step; it goes on from where the clock had counted (no stop
  /// since), else from job_step; plan_step is the plan's step then.
  [[nodiscard]] int step_tick(const StationTimes& times, int job_step, int plan_step) noexcept;
  /// The job step the stations' clock has reached at times (the step the next commands are for), or
  /// nothing when no base counts (after restart(), before the first step_tick()).
  [[nodiscard]] std::optional<int> job_step_now(const StationTimes& times) const noexcept;
  /// The plan step at the base: the plan is due at base_plan_step() + steps since the base.
  [[nodiscard]] int base_plan_step() const noexcept { return base_plan_step_; }
  /// The job step at the base.
  [[nodiscard]] int base_job_step() const noexcept { return base_job_step_; }

 private:
  [[nodiscard]] int since_base(const StationTimes& times) const noexcept;

  double step_us_;
  StationTimes base_{};
  int base_job_step_ = 0;
  int base_plan_step_ = 0;
  bool stepped_ = false;  // the last tick stepped the plan (else the base is stale)
  bool counts_ = false;   // the base was taken since the last restart()
};

}  // namespace hbeam::daemon
