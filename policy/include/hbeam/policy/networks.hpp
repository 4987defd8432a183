#pragma once

// Actor and critic networks of rMAPPO (and MAPPO with recurrent = false).
//
//   Trunk  = running input normalisation (std floored, clipped) -> [Linear -> act (-> LayerNorm)] x hidden.size()
//            -> GRU(rnn_hidden)              (recurrent = true, rMAPPO)
//            -> Linear(rnn_hidden) -> act     (recurrent = false, MAPPO ablation)
//   Actor  = Trunk(observation) -> GaussianHead(action_dim)
//   Critic = Trunk(global state) -> ValueHead(value_count)   (one value per agent)
//
// Chunk batch layout the trainer supplies (see types.hpp), for B chunks of T steps, N = T*B:
//   inputs          input_dim x N, sample (t, b) in column t*B + b (time-major)
//   h0              H x B, the hidden state stored at the first step of each chunk, BEFORE the
//                   episode-start reset (ignored, may be 0 x B, when recurrent = false)
//   episode_start   N, non-zero where an episode starts: the hidden state entering that step is
//                   zeroed (MAPPO's `1 - masks`)
//   actions         action_dim x N (the sampled, unclipped Gaussian actions)
// Per-sample loss inputs (old log-probs, advantages, active masks) are vectors of size N in
// the same column order; critic values/returns are value_count x N.
//
// Flat parameter vector order: for each MLP layer Linear (W, b) then LayerNorm (gain, bias),
// then the GRU (W_ih, W_hh, b_ih, b_hh) or the replacement Linear, then the head. gradients()
// has the same layout; backward() accumulates into it.

#include <cstdint>
#include <span>
#include <vector>

#include "hbeam/policy/gru.hpp"
#include "hbeam/policy/layers.hpp"
#include "hbeam/policy/running_mean_std.hpp"
#include "hbeam/policy/types.hpp"

namespace hbeam::policy {

/// Largest dimension accepted anywhere in a network (also bounds what a model file may ask).
inline constexpr Index kMaxDim = 4096;
/// Largest number of MLP layers in a trunk.
inline constexpr Index kMaxLayers = 16;

/// Shape of the shared trunk.
struct TrunkConfig {
  Index input_dim = 0;                       ///< observation (actor) / global state (critic) size
  std::vector<Index> hidden{64, 64};         ///< widths of the MLP layers
  bool layer_norm = true;                    ///< LayerNorm after each MLP activation
  Activation activation = Activation::relu;  ///< MLP nonlinearity
  bool recurrent = true;                     ///< GRU (rMAPPO) or Linear+activation (MAPPO)
  Index rnn_hidden = 64;                     ///< GRU hidden size / width of the replacement layer
  /// Inputs are scaled by 1 / sqrt(max(var, floor^2) + 1e-8). With 0 (every network before format 3)
  /// a feature that never varied is scaled by 1e4, so the first time it moves it hits the clip; with
  /// 1 no feature is ever amplified (the cell's features lie in [0, 1]) and wide ones are still scaled.
  double input_std_floor = 0.0;
};

/// Largest input_std_floor accepted (also bounds what a model file may ask).
inline constexpr double kMaxInputStdFloor = 1e6;

/// Shape of an actor network.
struct ActorConfig {
  TrunkConfig trunk;          ///< trunk on the agent's observation
  Index action_dim = 1;       ///< continuous action dimension
  double log_std_init = 0.0;  ///< initial log std of every action dimension
  double log_std_min = -5.0;  ///< log std is clamped to [log_std_min, log_std_max] ...
  double log_std_max = 2.0;   ///< ... i.e. std in [0.0067, 7.39] with the defaults
  bool squash = false;        ///< The action is tanh(mean) (MADDPG, MASAC), not the mean itself.
};

/// Shape of a critic network.
struct CriticConfig {
  TrunkConfig trunk;        ///< trunk on the global state
  Index value_count = 1;    ///< values per sample (one per agent)
};

/// Throws std::invalid_argument naming the first bad field.
void validate(const TrunkConfig& config);
/// Throws std::invalid_argument naming the first bad field.
void validate(const ActorConfig& config);
/// Throws std::invalid_argument naming the first bad field.
void validate(const CriticConfig& config);

/// Input normalisation + MLP + GRU/MLP block; parameters live in the owner's flat buffer.
template <typename T>
class Trunk {
 public:
  /// Builds the layers of `config` (validated).
  explicit Trunk(const TrunkConfig& config);
  /// Configuration.
  [[nodiscard]] const TrunkConfig& config() const noexcept { return config_; }
  /// Total parameters of all layers.
  [[nodiscard]] Index parameter_count() const noexcept;
  /// Binds the layers, in order, to consecutive slices starting at params / grads.
  void bind(T* params, T* grads) noexcept;
  /// MAPPO-style initialisation (orthogonal with activation gain, LayerNorm 1/0, GRU gain 1).
  void init(Rng& rng);
  /// Input size.
  [[nodiscard]] Index input_dim() const noexcept { return config_.input_dim; }
  /// Feature size handed to the head (rnn_hidden).
  [[nodiscard]] Index feature_dim() const noexcept { return config_.rnn_hidden; }
  /// Recurrent state size: rnn_hidden, or 0 when recurrent = false.
  [[nodiscard]] Index hidden_dim() const noexcept {
    return config_.recurrent ? config_.rnn_hidden : 0;
  }
  /// Running input statistics.
  [[nodiscard]] const RunningMeanStd& input_stats() const noexcept { return stats_; }
  /// The normaliser's mean in T (what forward subtracts).
  [[nodiscard]] const Vec<T>& normalizer_mean() const noexcept { return norm_mean_; }
  /// The normaliser's 1 / std in T (what forward multiplies by, before the clip).
  [[nodiscard]] const Vec<T>& normalizer_inv_std() const noexcept { return norm_inv_std_; }
  /// MLP layer `l` (l < config().hidden.size()).
  [[nodiscard]] const Linear<T>& linear(std::size_t l) const noexcept { return linears_[l]; }
  /// LayerNorm after MLP layer `l` (used when config().layer_norm).
  [[nodiscard]] const LayerNorm<T>& norm(std::size_t l) const noexcept { return norms_[l]; }
  /// The GRU (used when config().recurrent).
  [[nodiscard]] const Gru<T>& gru() const noexcept { return gru_; }
  /// The layer that replaces the GRU when not recurrent.
  [[nodiscard]] const Linear<T>& mlp_block() const noexcept { return mlp_block_; }
  /// Replaces the input statistics.
  void set_input_stats(const RunningMeanStd& stats);
  /// Merges a batch into the input statistics (columns with mask 0 are skipped).
  void update_input_stats(const MatCRef<T>& x, const Vec<T>* mask = nullptr);
  /// Forward over a chunk batch; caches what backward needs. Returns features (H x N).
  const Mat<T>& forward(const MatCRef<T>& x, const MatCRef<T>& h0, const Vec<T>& episode_start,
                        Index chunks);
  /// Features of the last forward.
  [[nodiscard]] const Mat<T>& features() const noexcept { return out_; }
  /// Hidden state after the last step of each chunk of the last forward (H x B; 0 x B if MLP).
  [[nodiscard]] Mat<T> last_hidden() const;
  /// Accumulates parameter gradients of the last forward given d(features) (H x N).
  void backward(const MatCRef<T>& d_features);

 private:
  void refresh_normalizer();

  TrunkConfig config_;
  RunningMeanStd stats_;
  Vec<T> norm_mean_;
  Vec<T> norm_inv_std_;
  std::vector<Linear<T>> linears_;
  std::vector<LayerNorm<T>> norms_;
  Gru<T> gru_;
  Linear<T> mlp_block_;  // replaces the GRU when recurrent = false
  // Cache of the last forward.
  Index chunks_ = 0;
  Vec<T> episode_start_;
  std::vector<Mat<T>> in_;   // in_[l]: input of MLP layer l; in_[L]: input of the GRU/block
  std::vector<Mat<T>> act_;  // act_[l]: activation output of MLP layer l
  std::vector<LayerNormCache<T>> ln_cache_;
  GruCache<T> gru_cache_;
  Mat<T> out_;
};

/// What Actor::forward returns.
template <typename T>
struct ActorForward {
  Mat<T> mean;         ///< action_dim x N Gaussian means
  Vec<T> log_std;      ///< action_dim clamped log std (state-independent)
  Mat<T> last_hidden;  ///< H x B hidden state after each chunk's last step
};

/// Policy network of one agent type; owns its flat parameter and gradient vectors.
template <typename T>
class Actor {
 public:
  /// Builds and initialises the network from `seed` (same seed -> same weights).
  Actor(const ActorConfig& config, std::uint64_t seed);
  Actor(const Actor&) = delete;
  Actor& operator=(const Actor&) = delete;
  /// Moves keep the parameter buffer (layer views stay valid).
  Actor(Actor&&) noexcept = default;
  /// Moves keep the parameter buffer (layer views stay valid).
  Actor& operator=(Actor&&) noexcept = default;
  ~Actor() = default;

  /// Configuration.
  [[nodiscard]] const ActorConfig& config() const noexcept { return config_; }
  /// Observation size.
  [[nodiscard]] Index input_dim() const noexcept { return trunk_.input_dim(); }
  /// Action size.
  [[nodiscard]] Index action_dim() const noexcept { return head_.action_dim(); }
  /// Recurrent state size (0 if not recurrent).
  [[nodiscard]] Index hidden_dim() const noexcept { return trunk_.hidden_dim(); }
  /// Flat parameter vector (layout in the file comment).
  [[nodiscard]] std::span<T> parameters() noexcept { return params_; }
  /// Flat parameter vector, read-only.
  [[nodiscard]] std::span<const T> parameters() const noexcept { return params_; }
  /// Flat gradient vector, same layout as parameters().
  [[nodiscard]] std::span<T> gradients() noexcept { return grads_; }
  /// Sets every gradient to zero.
  void zero_grad() noexcept;
  /// Trunk (layers and input statistics).
  [[nodiscard]] const Trunk<T>& trunk() const noexcept { return trunk_; }
  /// Gaussian head.
  [[nodiscard]] const GaussianHead<T>& head() const noexcept { return head_; }
  /// Lowers the learnable log std to at most cap (a schedule that anneals exploration).
  void cap_log_std(double cap) noexcept {
    auto raw = head_.raw_log_std();
    raw = raw.cwiseMin(static_cast<T>(cap));
  }
  /// Running observation statistics.
  [[nodiscard]] const RunningMeanStd& input_stats() const noexcept { return trunk_.input_stats(); }
  /// Replaces the observation statistics.
  void set_input_stats(const RunningMeanStd& stats) { trunk_.set_input_stats(stats); }
  /// Merges observations (input_dim x N, masked columns skipped) into the statistics.
  void update_input_stats(const MatCRef<T>& obs, const Vec<T>* mask = nullptr) {
    trunk_.update_input_stats(obs, mask);
  }

  /// Forward over a chunk batch (layout in the file comment); caches for backward.
  const ActorForward<T>& forward(const MatCRef<T>& obs, const MatCRef<T>& h0,
                                 const Vec<T>& episode_start, Index chunks);
  /// Joint log-probabilities (N) of actions (action_dim x N) under the last forward.
  [[nodiscard]] Vec<T> log_prob(const MatCRef<T>& actions) const;
  /// Entropy of the policy (the same for every sample: log std is state-independent).
  [[nodiscard]] T entropy() const { return head_.entropy(); }
  /// Samples actions for the last forward's means.
  [[nodiscard]] Mat<T> sample(Rng& rng) const { return head_.sample(out_.mean, rng); }
  /// Accumulates gradients of L = sum_n d_log_prob[n] log_prob_n + d_entropy[n] entropy_n
  /// for the last forward.
  void backward(const MatCRef<T>& actions, const Vec<T>& d_log_prob, const Vec<T>& d_entropy);
  /// Accumulates gradients given d(mean) (action_dim x N) and, optionally, d(clamped log std)
  /// (action_dim) for the last forward: the off-policy trainers' reparameterised gradients.
  void backward_mean(const MatCRef<T>& d_mean, const Vec<T>* d_log_std = nullptr);

 private:
  ActorConfig config_;
  AlignedVector<T> params_;
  AlignedVector<T> grads_;
  Trunk<T> trunk_;
  GaussianHead<T> head_;
  ActorForward<T> out_;
};

/// What Critic::forward returns.
template <typename T>
struct CriticForward {
  Mat<T> values;       ///< value_count x N (normalised space when a ValueNorm is used)
  Mat<T> last_hidden;  ///< H x B hidden state after each chunk's last step
};

/// Centralised value network on the global state; owns its flat parameter/gradient vectors.
template <typename T>
class Critic {
 public:
  /// Builds and initialises the network from `seed`.
  Critic(const CriticConfig& config, std::uint64_t seed);
  Critic(const Critic&) = delete;
  Critic& operator=(const Critic&) = delete;
  /// Moves keep the parameter buffer (layer views stay valid).
  Critic(Critic&&) noexcept = default;
  /// Moves keep the parameter buffer (layer views stay valid).
  Critic& operator=(Critic&&) noexcept = default;
  ~Critic() = default;

  /// Configuration.
  [[nodiscard]] const CriticConfig& config() const noexcept { return config_; }
  /// Global state size.
  [[nodiscard]] Index input_dim() const noexcept { return trunk_.input_dim(); }
  /// Values per sample.
  [[nodiscard]] Index value_count() const noexcept { return head_.outputs(); }
  /// Recurrent state size (0 if not recurrent).
  [[nodiscard]] Index hidden_dim() const noexcept { return trunk_.hidden_dim(); }
  /// Flat parameter vector.
  [[nodiscard]] std::span<T> parameters() noexcept { return params_; }
  /// Flat parameter vector, read-only.
  [[nodiscard]] std::span<const T> parameters() const noexcept { return params_; }
  /// Flat gradient vector, same layout as parameters().
  [[nodiscard]] std::span<T> gradients() noexcept { return grads_; }
  /// Sets every gradient to zero.
  void zero_grad() noexcept;
  /// Trunk (layers and input statistics).
  [[nodiscard]] const Trunk<T>& trunk() const noexcept { return trunk_; }
  /// Running global-state statistics.
  [[nodiscard]] const RunningMeanStd& input_stats() const noexcept { return trunk_.input_stats(); }
  /// Replaces the global-state statistics.
  void set_input_stats(const RunningMeanStd& stats) { trunk_.set_input_stats(stats); }
  /// Merges states (input_dim x N, masked columns skipped) into the statistics.
  void update_input_stats(const MatCRef<T>& state, const Vec<T>* mask = nullptr) {
    trunk_.update_input_stats(state, mask);
  }
  /// Forward over a chunk batch; caches for backward.
  const CriticForward<T>& forward(const MatCRef<T>& state, const MatCRef<T>& h0,
                                  const Vec<T>& episode_start, Index chunks);
  /// Accumulates gradients given d(values) (value_count x N) for the last forward.
  void backward(const MatCRef<T>& d_values);

 private:
  CriticConfig config_;
  AlignedVector<T> params_;
  AlignedVector<T> grads_;
  Trunk<T> trunk_;
  ValueHead<T> head_;
  CriticForward<T> out_;
};

extern template class Trunk<float>;
extern template class Trunk<double>;
extern template class Actor<float>;
extern template class Actor<double>;
extern template class Critic<float>;
extern template class Critic<double>;

}  // namespace hbeam::policy
