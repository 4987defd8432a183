#pragma once
/// @file Runs a scheduler over many jobs and summarises the results per plate count.

#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <vector>

#include "hbeam/sim/controller.hpp"

namespace hbeam::sim {

/// Summary of one group of jobs with the same plate count.
struct GroupStats {
  std::size_t plates = 0;              ///< Plates per job.
  std::size_t jobs = 0;                ///< Jobs run.
  std::size_t successes = 0;           ///< Jobs done within the step limit without collision.
  std::size_t collisions = 0;          ///< Jobs ended by a collision.
  double mean_makespan_steps = 0.0;    ///< Mean makespan; a failed job counts at max_steps.
  double mean_makespan_seconds = 0.0;  ///< The same in seconds.
  double mean_lb_steps = 0.0;          ///< Mean lower bound.
  double makespan_over_lb = 0.0;       ///< Ratio of the means.
  double mean_wait_steps = 0.0;        ///< Mean robot waiting time.
  double mean_team_reward = 0.0;       ///< Mean over jobs of the episode's summed team reward.
  std::vector<int> makespans;          ///< Every job's makespan (capped), in job order.
  /// Fraction of jobs that succeeded.
  [[nodiscard]] double success_rate() const noexcept {
    return jobs == 0 ? 0.0 : static_cast<double>(successes) / static_cast<double>(jobs);
  }
};

/// Makes a fresh controller; called once per worker thread.
using ControllerFactory = std::function<std::unique_ptr<Controller>()>;

/// Runs the controller over jobs and groups the results by plate count (ascending). Jobs are split
/// over `threads` workers; results do not depend on the thread count.
[[nodiscard]] std::vector<GroupStats> evaluate_jobs(const CellParams& params, const std::vector<Job>& jobs,
                                                    const ControllerFactory& factory, unsigned threads = 1);

/// The evaluator's standard jobs: `jobs_per_group` seeded random jobs for each plate count in
/// [min_plates, max_plates], grouped by plate count.
[[nodiscard]] std::vector<Job> standard_jobs(const CellParams& params, std::size_t min_plates,
                                             std::size_t max_plates, std::size_t jobs_per_group,
                                             std::uint64_t seed);

}  // namespace hbeam::sim
