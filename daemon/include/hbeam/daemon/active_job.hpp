#pragma once
/// @file The job the cell is running: what the stations confirmed of it, its plan once the start
/// prediction is in, its cell time and its figures. Plain state, no I/O: the Cell steps it and records it.

#include <array>
#include <chrono>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <optional>
#include <vector>

#include "hbeam/daemon/production_cycle.hpp"
#include "hbeam/daemon/production_record.hpp"
#include "hbeam/daemon/progress_supervisor.hpp"
#include "hbeam/sim/cell_state.hpp"

namespace hbeam::daemon {

/// A job's progress in plain numbers, all zero without a job (for samples that must not allocate).
struct JobProgress {
  std::int64_t id = 0;           ///< job id
  int plates_done = 0;           ///< plates the stations confirmed done
  int plates_total = 0;          ///< plates of the job
  int steps = 0;                 ///< control steps so far (its makespan so far)
  int lb_steps = 0;              ///< lower bound
  int predicted_steps = 0;       ///< predicted at start
  double eta_s = 0.0;            ///< wall seconds to the latest lookahead's end
};

/// The active job.
struct ActiveJob {
  std::int64_t id = 0;                     ///< the record's job id (0 until created)
  sim::Job job;                            ///< its plates
  std::optional<std::uint64_t> seed;       ///< the seed of a generated job
  sim::CellState start;                    ///< the plan's first state
  std::optional<ProductionCycle> cycle;    ///< made once the start prediction is in
  std::array<sim::PlateStatus, sim::kMaxPlates> plates{};  ///< as the stations confirmed them
  int plates_done = 0;                     ///< plates confirmed done
  int in_progress_plate = -1;              ///< a plate started and not yet confirmed done, or -1
  int step = 0;                            ///< control steps of this job (cell time)
  int lb_steps = 0;                        ///< its lower bound
  int predicted_steps = 0;                 ///< the start prediction (0: none)
  int eta_makespan_steps = 0;              ///< the latest lookahead's makespan
  ProgressSupervisor progress;             ///< the pace checks: a lost station, a stall
  bool resync = false;                     ///< re-base the plan on the stations at the next step
  bool lookahead_due = false;              ///< a plate event: a fresh lookahead once the step is sent
  std::chrono::steady_clock::time_point planning_since{};    ///< when the start prediction was asked for
  std::chrono::steady_clock::time_point checkpointed_at{};   ///< the last progress checkpoint
  std::uint64_t generation = 0;            ///< tells this job's late replies from the next job's

  /// A new job of the cell's params (checked before): every plate pending, nothing recorded yet.
  [[nodiscard]] static ActiveJob fresh(const sim::Job& job, std::optional<std::uint64_t> seed,
                                       const sim::CellParams& params);
  /// The unfinished job of the record after a restart. A plate that was in progress lost its programs
  /// with the restart: it is pending again (its index is added to lost_plates), never done twice.
  [[nodiscard]] static ActiveJob resumed(const JobRow& row, std::vector<int>& lost_plates);

  /// Plan steps left to the latest lookahead's end.
  [[nodiscard]] int remaining_steps() const noexcept;
  /// The job's progress; eta in wall seconds at dt (cell seconds a step) and time_scale.
  [[nodiscard]] JobProgress progress_figures(double dt, double time_scale) const noexcept;
  /// The "job" object of the cell's status: plates as the stations confirmed them, the plan's step
  /// and gripper phase, LB, prediction and ETA.
  [[nodiscard]] nlohmann::json status_json(double dt, double time_scale) const;
};

/// "gripping", "carrying", "cooperating", "returning", "final_return" or "done".
[[nodiscard]] const char* to_string(sim::GripperPhase phase) noexcept;

}  // namespace hbeam::daemon
