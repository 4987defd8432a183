#pragma once
/// @file The tanh-squashed Gaussian policy of MASAC (SAC's appendix C), reparameterised:
/// u = mean + std * eps with eps ~ N(0, 1) drawn by the caller, action a = tanh(u), and
/// log pi(a) = sum_i [log N(u_i; mean_i, std_i) - log(1 - tanh(u_i)^2)], the change-of-variables term
/// computed stably as 2 (log 2 - u - softplus(-2u)). Batches are A x N, one column per sample.

#include "hbeam/policy/types.hpp"

namespace hbeam::policy {

/// A batch of reparameterised samples.
template <typename T>
struct SquashedSample {
  Mat<T> action;    ///< tanh(u), A x N, in (-1, 1)
  Vec<T> log_prob;  ///< joint log density of each column's action (N)
};

/// Samples for means (A x N), a state-independent log std (A) and standard normal noise eps (A x N).
template <typename T>
[[nodiscard]] SquashedSample<T> squashed_gaussian_sample(const MatCRef<T>& mean, const Vec<T>& log_std,
                                                         const MatCRef<T>& eps);

/// Gradients through squashed_gaussian_sample, eps held fixed: given d(loss)/d(action) (A x N) and
/// d(loss)/d(log_prob) (N), writes d(loss)/d(mean) (A x N) and d(loss)/d(log_std) (A).
template <typename T>
void squashed_gaussian_backward(const SquashedSample<T>& sample, const Vec<T>& log_std, const MatCRef<T>& eps,
                                const MatCRef<T>& d_action, const Vec<T>& d_log_prob, Mat<T>& d_mean,
                                Vec<T>& d_log_std);

/// SAC's temperature loss J(log alpha) = -alpha * mean_active(log_prob + target_entropy), and its
/// gradient: descending it raises alpha while the policy's entropy is below the target.
template <typename T>
struct TemperatureLoss {
  T loss = T(0);      ///< J
  T d_log_alpha = T(0);  ///< dJ / d log alpha
};

/// The temperature loss over the active samples (mask non-zero); zero when none is active.
template <typename T>
[[nodiscard]] TemperatureLoss<T> temperature_loss(T log_alpha, const Vec<T>& log_prob, const Vec<T>& mask,
                                                  T target_entropy);

}  // namespace hbeam::policy
