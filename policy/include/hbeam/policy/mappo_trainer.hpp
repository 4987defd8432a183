#pragma once
/// @file rMAPPO (and MAPPO) training on the work cell environment: parallel rollouts with staggered
/// resets and a training time limit whose cuts are bootstrapped, GAE on denormalised values, masked
/// clipped PPO on recurrent chunks stopped early on approximate KL, Adam or RMSprop with warm-up,
/// linear lr decay, an optional curriculum over plate counts.

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "hbeam/policy/model_file.hpp"
#include "hbeam/policy/trainer.hpp"
#include "hbeam/sim/cell_params.hpp"
#include "hbeam/sim/evaluation.hpp"

namespace hbeam::policy {

/// One stage of a curriculum: jobs of min_plates..max_plates plates.
struct PlateStage {
  std::size_t min_plates = 1;  ///< Fewest plates of the stage's jobs.
  std::size_t max_plates = 1;  ///< Most plates of the stage's jobs.
};

/// Every training setting. The defaults are the reference MAPPO's where it has one (Adam, std 1,
/// entropy 0.01); the shipped models were trained before issue #15 with RMSprop, std 0.37, entropy
/// 0.005, no time limit and no KL stop (their .json notes say how).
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
  double entropy_coef = 0.01;      ///< Entropy bonus (the reference MAPPO's).
  double max_grad_norm = 10.0;     ///< Global gradient-norm clip per network.
  double actor_lr = 5e-4;          ///< Initial actor learning rate.
  double critic_lr = 5e-4;         ///< Initial critic learning rate.
  double final_lr_fraction = 0.1;  ///< Learning rates decay linearly to this fraction.
  bool adam = true;                ///< Adam (bias-corrected); false: RMSprop, the paper's option.
  int rmsprop_warmup = 100;        ///< RMSprop's lr rises linearly over this many updates (0: none).
  double target_kl = 0.02;         ///< Epochs stop once an actor's mini-batch approx KL exceeds this (0: never).
  bool value_norm = true;          ///< Normalise value targets (ValueNorm).
  int hidden = 64;                 ///< Width of every hidden layer and the GRU.
  double log_std_init = 0.0;       ///< Initial log std of the actions (std 1, as the reference).
  double log_std_min = -2.3;       ///< Floor of the log std (std 0.1): exploration never collapses.
  /// When set, from anneal_from of the run the log std is capped, the cap falling linearly from where
  /// it stood then to this value at the end (the deterministic policy must then do what noise did).
  std::optional<double> anneal_log_std_to;
  double anneal_from = 0.75;       ///< Fraction of the run's iterations where the anneal starts.
  double input_std_floor = 1.0;    ///< Floor of the input normaliser's std (networks.hpp): no feature amplified.
  /// Training episodes are cut after this many times their job's LB steps (at most the cell's
  /// max_steps - 1); the cut is a truncation whose state is bootstrapped, not a terminal. 0: no cut
  /// but the cell's own step limit (terminal). The cell's max_steps (and the daemon) are untouched.
  double train_step_limit_factor = 3.0;
  bool stagger_resets = true;      ///< Env e's first episode is cut at (e+1)/envs of its limit, not counted.
  std::vector<PlateStage> curriculum;  ///< Stages in equal shares of the run (empty: min..max_plates).
  bool eval_sampled = true;        ///< Validation also runs the sampled policy, not only the mean.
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
  /// model's shapes differ from this configuration's or it was trained on an older observation layout.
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
  /// Validation of the mean policy of a model on the trainer's validation jobs (the current stage's).
  [[nodiscard]] std::vector<sim::GroupStats> validate(const Model& model) const;
  /// Validation of the sampled policy (actions drawn from the Gaussian, a fixed seed per job).
  [[nodiscard]] std::vector<sim::GroupStats> validate_sampled(const Model& model) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace hbeam::policy
