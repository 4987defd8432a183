#pragma once
/// @file Centralised action-value network Q(x) of the off-policy learners (MADDPG, MASAC): x is every
/// agent's observation followed by every agent's action; an MLP with ReLU to one value per sample.
/// Unlike the PPO critic it gives d Q / d x, which carries the critic's gradient into the actors.

#include <cstdint>
#include <span>
#include <vector>

#include "hbeam/policy/layers.hpp"
#include "hbeam/policy/running_mean_std.hpp"
#include "hbeam/policy/types.hpp"

namespace hbeam::policy {

/// Shape of a Q network.
struct QNetworkConfig {
  Index input_dim = 0;               ///< observations plus actions of all agents
  std::vector<Index> hidden{128, 128};  ///< widths of the ReLU layers

  /// Throws std::invalid_argument naming the first bad field.
  void validate() const;
};

/// Running input normalisation -> [Linear -> ReLU] x hidden.size() -> Linear(1). Parameters and
/// gradients are flat vectors (each Linear's W then b, in order); backward() accumulates.
template <typename T>
class QNetwork {
 public:
  /// Builds and initialises the network from `seed` (orthogonal, ReLU gain; output gain 1).
  QNetwork(const QNetworkConfig& config, std::uint64_t seed);
  QNetwork(const QNetwork&) = delete;
  QNetwork& operator=(const QNetwork&) = delete;
  /// Moves keep the parameter buffer (layer views stay valid).
  QNetwork(QNetwork&&) noexcept = default;
  /// Moves keep the parameter buffer (layer views stay valid).
  QNetwork& operator=(QNetwork&&) noexcept = default;
  ~QNetwork() = default;

  /// Configuration.
  [[nodiscard]] const QNetworkConfig& config() const noexcept { return config_; }
  /// Input size.
  [[nodiscard]] Index input_dim() const noexcept { return config_.input_dim; }
  /// Flat parameters.
  [[nodiscard]] std::span<T> parameters() noexcept { return params_; }
  /// Flat parameters, read-only.
  [[nodiscard]] std::span<const T> parameters() const noexcept { return params_; }
  /// Flat gradients, same layout.
  [[nodiscard]] std::span<T> gradients() noexcept { return grads_; }
  /// Sets every gradient to zero.
  void zero_grad() noexcept;
  /// Running input statistics.
  [[nodiscard]] const RunningMeanStd& input_stats() const noexcept { return stats_; }
  /// Replaces the input statistics.
  void set_input_stats(const RunningMeanStd& stats);
  /// Merges a batch (input_dim x N) into the input statistics.
  void update_input_stats(const MatCRef<T>& x);
  /// Q values (1 x N) of inputs x (input_dim x N); caches what backward needs.
  const Mat<T>& forward(const MatCRef<T>& x);
  /// Accumulates parameter gradients given d(Q) (1 x N) of the last forward; writes d(x) when not null.
  void backward(const MatCRef<T>& d_q, Mat<T>* d_x);

 private:
  void refresh_normalizer();

  QNetworkConfig config_;
  AlignedVector<T> params_;
  AlignedVector<T> grads_;
  std::vector<Linear<T>> layers_;
  RunningMeanStd stats_;
  Vec<T> mean_;
  Vec<T> inv_std_;
  std::vector<Mat<T>> in_;  // in_[l]: input of layer l (in_[0] the normalised x)
  Mat<T> out_;
};

extern template class QNetwork<float>;
extern template class QNetwork<double>;

}  // namespace hbeam::policy
