#pragma once
/// @file MADDPG and MASAC, the paper's off-policy baselines, on the work cell environment: parallel
/// environments feeding a replay buffer, one centralised critic (MASAC: twin critics) over every agent's
/// observation and action with soft-updated targets, per-type shared actors (gripper, welder) without
/// recurrence. MADDPG: deterministic tanh actors with Gaussian exploration noise. MASAC: tanh-squashed
/// Gaussian actors with the log-prob correction and an automatically tuned temperature per actor.
/// Masked (invalid) timesteps are handled as in rMAPPO: an inactive agent's action is ignored by the cell,
/// stored as 0, and contributes nothing to its actor's loss or temperature.

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "hbeam/policy/model_file.hpp"
#include "hbeam/policy/trainer.hpp"
#include "hbeam/sim/cell_params.hpp"
#include "hbeam/sim/evaluation.hpp"

namespace hbeam::policy {

/// Which off-policy learner.
enum class OffPolicyAlgorithm : std::uint8_t { maddpg, masac };

/// Every setting of an off-policy run, with the defaults the shipped models use.
struct OffPolicyConfig {
  OffPolicyAlgorithm algorithm = OffPolicyAlgorithm::masac;  ///< MADDPG or MASAC.
  std::size_t min_plates = 6;        ///< Training jobs have min_plates..max_plates plates.
  std::size_t max_plates = 10;       ///< See min_plates.
  std::uint64_t seed = 1;            ///< Seeds weights, jobs, noise and replay sampling.
  int envs = 16;                     ///< Environments stepped together.
  int steps_per_iteration = 200;     ///< Steps per environment per iteration (as rMAPPO's rollout).
  std::int64_t total_steps = 2'000'000;  ///< Environment steps to train for.
  std::int64_t buffer_capacity = 200'000;  ///< Replay buffer size, in joint transitions.
  int batch_size = 256;              ///< Transitions per gradient update.
  std::int64_t warmup_steps = 10'000;  ///< Uniform random actions, and no update, for these first steps.
  int update_every = 32;             ///< Environment steps per gradient update.
  double gamma = 0.99;               ///< Discount.
  double tau = 0.005;                ///< Target networks' soft-update rate.
  double actor_lr = 3e-4;            ///< Adam learning rate of the actors.
  double critic_lr = 3e-4;           ///< Adam learning rate of the critic(s).
  double alpha_lr = 3e-4;            ///< MASAC: Adam learning rate of log alpha.
  double initial_alpha = 0.1;        ///< MASAC: initial temperature.
  double target_entropy = -1.0;      ///< MASAC: target entropy per agent (minus the action dimension).
  double exploration_std = 0.1;      ///< MADDPG: std of the Gaussian noise added to the action.
  double action_l2 = 1e-3;           ///< MADDPG: penalty on the actors' squared pre-tanh output.
  double reward_scale = 0.1;         ///< The shared reward is multiplied by this for the critic.
  double max_grad_norm = 10.0;       ///< Global gradient-norm clip per network.
  int hidden = 64;                   ///< Actor width (MAPPO's actor layers).
  int critic_hidden = 128;           ///< Critic width (two ReLU layers).
  double log_std_init = -1.0;        ///< MASAC: initial log std of the actors.
  unsigned threads = 2;              ///< Threads for validation (training itself is deterministic).
  int eval_every = 10;               ///< Iterations between evaluations of the mean policy (0: never).
  std::size_t eval_jobs = 10;        ///< Validation jobs per plate count.

  /// Throws std::invalid_argument naming a bad value.
  void validate() const;
};

/// Name of an algorithm as hbeam-train spells it ("maddpg", "masac").
[[nodiscard]] const char* to_string(OffPolicyAlgorithm algorithm) noexcept;

/// The off-policy trainer. Owns the networks, their targets, the replay buffer and the environments.
class OffPolicyTrainer final : public Trainer {
 public:
  /// Builds networks, buffer and environments; throws std::invalid_argument on a bad configuration.
  OffPolicyTrainer(const OffPolicyConfig& config, const sim::CellParams& params);
  ~OffPolicyTrainer() override;
  OffPolicyTrainer(const OffPolicyTrainer&) = delete;
  OffPolicyTrainer& operator=(const OffPolicyTrainer&) = delete;

  /// One iteration: envs x steps_per_iteration steps with the updates they are due, maybe a validation.
  IterationStats iterate() override;
  /// True once total_steps environment steps have been taken.
  [[nodiscard]] bool finished() const noexcept override;
  /// Iterations in the whole run.
  [[nodiscard]] int total_iterations() const noexcept override;
  /// The current actors ("gripper", "welder", tanh outputs) as a model; no critic is stored.
  [[nodiscard]] Model model() const override;
  /// The model with the best validation result so far (the current one if never evaluated).
  [[nodiscard]] const Model& best_model() const noexcept override;
  /// Gradient updates done so far.
  [[nodiscard]] std::int64_t updates() const noexcept;
  /// Mean value the current critic gives the deterministic actions (tanh of the mean) of `actors` (a
  /// model() of this trainer) on `samples` transitions drawn from the replay buffer with a fixed seed:
  /// how the learners' progress is checked against the critic they climb. Throws std::logic_error
  /// while the buffer is empty, ModelError when `actors` lacks the gripper or welder actor.
  [[nodiscard]] double mean_q(const Model& actors, Index samples) const;
  /// Current temperatures (gripper, welder); MADDPG: zeros.
  [[nodiscard]] std::pair<double, double> temperatures() const noexcept;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace hbeam::policy
