#pragma once
/// @file What every trainer (rMAPPO/MAPPO, MADDPG, MASAC) offers hbeam-train: iterations with the same
/// statistics, and the model files the evaluator and hbeamd run.

#include <cstdint>
#include <vector>

#include "hbeam/policy/model_file.hpp"

namespace hbeam::policy {

/// Episodes of one plate count that ended in an iteration.
struct GroupEpisodes {
  std::size_t plates = 0;       ///< Plates per job.
  int episodes = 0;             ///< Episodes that ended.
  double mean_reward = 0;       ///< Their mean team return.
  double makespan_over_lb = 0;  ///< Sum of makespans (cap for failed) over sum of LBs.
  double success_rate = 0;      ///< Share that succeeded.
};

/// What one iteration did.
struct IterationStats {
  int iteration = 0;                  ///< 1-based.
  std::int64_t env_steps = 0;         ///< Environment steps so far.
  int episodes = 0;                   ///< Episodes that ended in this iteration.
  double mean_episode_reward = 0;     ///< Mean team return of those episodes (NaN if none).
  double success_rate = 0;            ///< Of those episodes.
  double makespan_over_lb = 0;        ///< Sum of makespans over sum of LBs of those (cap for failed).
  double policy_loss = 0;             ///< Mean over mini-batches, both actors.
  double value_loss = 0;              ///< Mean over mini-batches.
  double entropy = 0;                 ///< Policy entropy.
  double approx_kl = 0;               ///< Mean approximate KL.
  double clip_fraction = 0;           ///< Mean clipped fraction.
  double grad_norm = 0;               ///< Mean pre-clip actor gradient norm.
  double actor_lr = 0;                ///< Learning rate used.
  double steps_per_second = 0;        ///< Environment steps per wall second this iteration.
  bool evaluated = false;             ///< Whether the mean policy was evaluated after it.
  double eval_makespan_over_lb = 0;   ///< Validation makespan over LB (mean policy).
  double eval_success_rate = 0;       ///< Validation success rate.
  bool imitation = false;             ///< Whether this iteration cloned the teacher instead of PPO.
  double temperature = 0;             ///< MASAC: mean entropy temperature of the actors (else 0).
  int truncated = 0;                  ///< Of the ended episodes, those cut by the training time limit.
  int resets = 0;                     ///< PPO: environment resets, the staggered first cuts included.
  int updates = 0;                    ///< PPO mini-batch updates taken (fewer when KL stopped them).
  bool kl_stopped = false;            ///< Whether the approx-KL target stopped the epochs early.
  double log_std = 0;                 ///< PPO: mean log std of the actors after the update.
  int stage = 0;                      ///< PPO: 0-based curriculum stage of the iteration.
  double eval_sampled_success_rate = -1;   ///< Validation success of the sampled policy (-1: not run).
  double eval_sampled_makespan_over_lb = 0;  ///< Validation makespan over LB of the sampled policy.
  std::vector<GroupEpisodes> groups;  ///< The ended episodes per plate count.
};

/// A training run: iterate() until finished(), then take model() or best_model().
class Trainer {
 public:
  virtual ~Trainer() = default;
  /// One iteration: collect experience, update, maybe evaluate.
  virtual IterationStats iterate() = 0;
  /// True once the run's environment steps have been taken.
  [[nodiscard]] virtual bool finished() const noexcept = 0;
  /// Iterations in the whole run.
  [[nodiscard]] virtual int total_iterations() const noexcept = 0;
  /// The current actors as a model.
  [[nodiscard]] virtual Model model() const = 0;
  /// The model with the best validation result so far (the current one if never evaluated).
  [[nodiscard]] virtual const Model& best_model() const noexcept = 0;
};

}  // namespace hbeam::policy
