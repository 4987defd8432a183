#pragma once

// PPO / MAPPO losses with their gradients w.r.t. their inputs.
//
// Every loss takes a per-sample active mask (non-zero = active). Masked samples contribute
// nothing: not to the value, not to the normaliser (the mean is over active samples only), not
// to the gradient (exactly zero there). With no active sample the loss and gradient are zero.
// All inputs of one call have the same shape (vectors of size N, or value_count x N matrices
// for the value loss), in the chunk batch's column order.

#include "hbeam/policy/types.hpp"

namespace hbeam::policy {

/// Masked mean and its gradient.
template <typename T>
struct MaskedMean {
  T value = T(0);  ///< sum(mask * x) / sum(mask)
  Vec<T> grad;     ///< d value / d x = mask / sum(mask)
};

/// Mean of x over active samples, with its gradient.
template <typename T>
[[nodiscard]] MaskedMean<T> masked_mean(const Vec<T>& x, const Vec<T>& mask);

/// Result of the PPO clipped surrogate.
template <typename T>
struct PpoSurrogate {
  T loss = T(0);         ///< -mean_active(min(r A, clip(r, 1-eps, 1+eps) A))
  Vec<T> d_log_prob;     ///< d loss / d new log-prob (N)
  T clip_fraction = T(0);  ///< share of active samples with |r - 1| > eps
  T approx_kl = T(0);    ///< mean_active((r - 1) - log r), Schulman's k3 estimator
};

/// PPO clipped surrogate with r = exp(log_prob - old_log_prob); to be minimised.
template <typename T>
[[nodiscard]] PpoSurrogate<T> ppo_surrogate(const Vec<T>& log_prob, const Vec<T>& old_log_prob,
                                           const Vec<T>& advantage, const Vec<T>& mask,
                                           T clip_eps = T(0.2));

/// The whole actor objective L = surrogate - entropy_coef * mean_active(entropy).
template <typename T>
struct PpoActorLoss {
  T loss = T(0);          ///< total, to be minimised
  T policy_loss = T(0);   ///< surrogate part
  T entropy = T(0);       ///< mean entropy over active samples
  Vec<T> d_log_prob;      ///< d L / d log_prob, feed to Actor::backward
  Vec<T> d_entropy;       ///< d L / d per-sample entropy, feed to Actor::backward
  T clip_fraction = T(0);  ///< see PpoSurrogate
  T approx_kl = T(0);     ///< see PpoSurrogate
};

/// Surrogate plus entropy bonus; `entropy` holds each sample's policy entropy (N).
template <typename T>
[[nodiscard]] PpoActorLoss<T> ppo_actor_loss(const Vec<T>& log_prob, const Vec<T>& old_log_prob,
                                            const Vec<T>& advantage, const Vec<T>& entropy,
                                            const Vec<T>& mask, T clip_eps, T entropy_coef);

/// Options of the critic loss.
struct ValueLossConfig {
  bool clipped = true;        ///< MAPPO: max(unclipped, clipped) error
  double clip_eps = 0.2;      ///< v_clipped = v_old + clamp(v - v_old, -clip_eps, clip_eps)
  bool huber = false;         ///< Huber instead of 0.5 e^2
  double huber_delta = 10.0;  ///< Huber threshold (MAPPO's default)
};

/// Result of the critic loss.
template <typename T>
struct ValueLoss {
  T loss = T(0);  ///< mean over active entries of max(f(R - v), f(R - v_clipped))
  Mat<T> d_values;  ///< d loss / d v, same shape as v
};

/// MAPPO value loss; f(e) = e^2 / 2 or Huber(e). values, old_values (the stored predictions),
/// returns and mask share one shape; with a ValueNorm, pass returns already normalised.
template <typename T>
[[nodiscard]] ValueLoss<T> value_loss(const Mat<T>& values, const Mat<T>& old_values,
                                     const Mat<T>& returns, const Mat<T>& mask,
                                     const ValueLossConfig& config = {});

/// Huber function: e^2 / 2 for |e| <= delta, else delta (|e| - delta / 2).
template <typename T>
[[nodiscard]] T huber(T e, T delta) noexcept;

}  // namespace hbeam::policy
