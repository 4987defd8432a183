#pragma once
// What the on-policy and off-policy trainers share: threads, training jobs, episode bookkeeping and
// validation. Internal to the policy module.

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <utility>
#include <thread>
#include <vector>

#include "hbeam/policy/model_file.hpp"
#include "hbeam/policy/rng.hpp"
#include "hbeam/policy/trainer.hpp"
#include "hbeam/policy/types.hpp"
#include "hbeam/sim/cell_params.hpp"
#include "hbeam/sim/evaluation.hpp"
#include "hbeam/sim/job.hpp"
#include "hbeam/sim/observation.hpp"

namespace hbeam::policy::detail {

/// The cell's sizes in the module's index type.
inline constexpr Index kAgents = static_cast<Index>(sim::kAgentCount);
/// Welders.
inline constexpr Index kWelders = static_cast<Index>(sim::kWelderCount);
/// G's observation size.
inline constexpr Index kObsG = static_cast<Index>(sim::kGripperObservationSize);
/// A welder's observation size.
inline constexpr Index kObsW = static_cast<Index>(sim::kWelderObservationSize);
/// The PPO critic's global state size.
inline constexpr Index kState = static_cast<Index>(sim::kGlobalStateSize);

/// Runs fn(0..n-1) on up to `threads` threads; fn(i) for different i must not share state.
template <typename Fn>
void parallel_for(unsigned threads, Index n, Fn fn) {
  if (threads <= 1 || n <= 1) {
    for (Index i = 0; i < n; ++i) fn(i);
    return;
  }
  std::vector<std::thread> pool;
  const Index workers = std::min<Index>(static_cast<Index>(threads), n);
  for (Index w = 1; w < workers; ++w) {
    pool.emplace_back([&, w] {
      for (Index i = w; i < n; i += workers) fn(i);
    });
  }
  for (Index i = 0; i < n; i += workers) fn(i);
  for (auto& t : pool) t.join();
}

/// The settings every trainer has.
struct RunSettings {
  std::size_t min_plates;    ///< Fewest plates of a training job.
  std::size_t max_plates;    ///< Most plates of a training job.
  int envs;                  ///< Environments.
  std::int64_t total_steps;  ///< Environment steps of the run.
  unsigned threads;          ///< Worker threads.
  int eval_every;            ///< Iterations between validations (0: never).
  std::size_t eval_jobs;     ///< Validation jobs per plate count.
};

/// Throws std::invalid_argument "<who>: <what is wrong>" for the first bad shared setting.
void validate_run_settings(const char* who, const RunSettings& s);

/// One training episode that ended.
struct EpisodeRecord {
  std::size_t plates = 0;  ///< Plates of its job.
  bool success = false;    ///< Whether it succeeded.
  int makespan = 0;        ///< Makespan, or the step cap when it failed.
  int lb = 0;              ///< The job's lower bound.
  double reward = 0.0;     ///< Team return.
  bool truncated = false;  ///< Cut by the training time limit.
};

/// A random training job of min_plates..max_plates plates from the environment's own stream.
[[nodiscard]] sim::Job random_training_job(const sim::CellParams& params, std::size_t min_plates,
                                           std::size_t max_plates, Rng& rng);

/// Fills the episode statistics of `stats` (episodes, reward, success, makespan over LB, groups).
void summarize_episodes(const std::vector<std::vector<EpisodeRecord>>& finished, IterationStats& stats);

/// Makespan over LB (sum over sum) and success rate of a validation run.
struct ValidationScore {
  double makespan_over_lb = 0.0;  ///< Sum of mean makespans over sum of mean LBs, job-weighted.
  double success_rate = 0.0;      ///< Jobs done over jobs run.
};

/// Runs a model's mean policy over jobs (LearnedController) and scores it.
[[nodiscard]] std::vector<sim::GroupStats> validate_model(const sim::CellParams& params,
                                                          const std::vector<sim::Job>& jobs, const Model& model,
                                                          unsigned threads);

/// The score of validation groups.
[[nodiscard]] ValidationScore score(const std::vector<sim::GroupStats>& groups) noexcept;

/// Validates a run's model every eval_every iterations (and after the last) and keeps the best one;
/// with eval_every 0 the best is always the current model.
class BestModel {
 public:
  /// Starts with the untrained model.
  explicit BestModel(Model initial) : best_(std::move(initial)) {}
  /// After iteration `iteration`: snapshot() gives the current model, validate(model) its groups.
  template <typename Snapshot, typename Validate>
  void after_iteration(int iteration, bool last, int eval_every, Snapshot&& snapshot, Validate&& validate,
                       IterationStats& stats) {
    if (eval_every > 0 && (iteration % eval_every == 0 || last)) {
      Model current = snapshot();
      const ValidationScore v = score(validate(current));
      stats.evaluated = true;
      stats.eval_makespan_over_lb = v.makespan_over_lb;
      stats.eval_success_rate = v.success_rate;
      if (v.makespan_over_lb < best_score_) {
        best_score_ = v.makespan_over_lb;
        best_ = std::move(current);
      }
    } else if (eval_every == 0) {
      best_ = snapshot();
    }
  }
  /// The best validated model so far.
  [[nodiscard]] const Model& best() const noexcept { return best_; }
  /// Replaces the model kept (a run continued from a file).
  void reset(Model model) { best_ = std::move(model); }
  /// Starts over on other validation jobs (a new curriculum stage): the next validation wins.
  void restart(Model model) {
    best_ = std::move(model);
    best_score_ = std::numeric_limits<double>::infinity();
  }

 private:
  Model best_;
  double best_score_ = std::numeric_limits<double>::infinity();
};

}  // namespace hbeam::policy::detail
