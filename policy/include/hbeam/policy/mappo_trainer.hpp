#pragma once
/// @file rMAPPO (and MAPPO) training on the work cell environment: parallel rollouts, GAE on
/// denormalised values, masked clipped PPO on recurrent chunks, RMSprop or Adam, linear lr decay.

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "hbeam/policy/model_file.hpp"
#include "hbeam/policy/trainer.hpp"
#include "hbeam/sim/cell_params.hpp"
#include "hbeam/sim/evaluation.hpp"

namespace hbeam::policy {

/// Every training setting, with the defaults the shipped models use.
struct TrainerConfig {
  bool recurrent = true;           ///< rMAPPO (GRU) or MAPPO (an MLP layer in its place).
  std::size_t min_plates = 6;      ///< Training jobs have min_plates..max_plates plates.
  std::size_t max_plates = 10;     ///< See min_plates.
  std::uint64_t seed = 1;          ///< Seeds weights, jobs and action noise.
  int envs = 16;                   ///< Environments stepped in parallel.
  int rollout_steps = 200;         ///< Steps per environment per iteration (a multiple of chunk_length).
  int chunk_length = 10;           ///< Recurrent training chunk (data chunk length).
  int ppo_epochs = 5;              ///< Passes over each rollout.
  int mini_batches = 2;            ///< Mini-batches per pass.
  double clip_eps = 0.2;           ///< PPO clip epsilon (policy and value).
  double gamma = 0.995;            ///< Discount.
  double gae_lambda = 0.95;        ///< GAE lambda.
  double entropy_coef = 0.005;     ///< Entropy bonus.
  double max_grad_norm = 10.0;     ///< Global gradient-norm clip per network.
  double actor_lr = 5e-4;          ///< Initial actor learning rate.
  double critic_lr = 5e-4;         ///< Initial critic learning rate.
  double final_lr_fraction = 0.1;  ///< Learning rates decay linearly to this fraction.
  bool adam = false;               ///< Adam instead of RMSprop.
  bool value_norm = true;          ///< Normalise value targets (ValueNorm).
  int hidden = 64;                 ///< Width of every hidden layer and the GRU.
  double log_std_init = -1.0;      ///< Initial log std of the actions (std 0.37).
  std::int64_t total_steps = 2'000'000;  ///< Environment steps to train for.
  unsigned threads = 2;                  ///< Worker threads for rollouts and updates (1: deterministic).
  int eval_every = 10;                   ///< Iterations between evaluations of the mean policy (0: never).
  std::size_t eval_jobs = 10;            ///< Validation jobs per plate count.
  int imitation_iterations = 0;          ///< First iterations clone the lowest-first rule (DAgger), then PPO.

  /// Throws std::invalid_argument naming a bad value.
  void validate() const;
};

/// The trainer. Owns the networks, the environments and the optimisers.
class MappoTrainer final : public Trainer {
 public:
  /// Builds networks and environments; throws on a bad configuration.
  MappoTrainer(const TrainerConfig& config, const sim::CellParams& params);
  ~MappoTrainer() override;
  MappoTrainer(const MappoTrainer&) = delete;
  MappoTrainer& operator=(const MappoTrainer&) = delete;

  /// Continues from a saved model (curriculum, resumption): its actors, critic, input statistics and
  /// value normaliser replace the fresh ones; optimiser state starts anew. Throws ModelError when the
  /// model's shapes differ from this configuration's.
  void load(const Model& model);

  /// One iteration: collect rollouts, update, maybe evaluate.
  IterationStats iterate() override;
  /// True once total_steps environment steps have been taken.
  [[nodiscard]] bool finished() const noexcept override;
  /// Iterations in the whole run.
  [[nodiscard]] int total_iterations() const noexcept override;
  /// The current networks as a model (actors "gripper" and "welder", and the critic).
  [[nodiscard]] Model model() const override;
  /// The model with the best validation result so far (the current one if never evaluated).
  [[nodiscard]] const Model& best_model() const noexcept override;
  /// Validation of the mean policy of a model on the trainer's validation jobs.
  [[nodiscard]] std::vector<sim::GroupStats> validate(const Model& model) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace hbeam::policy
