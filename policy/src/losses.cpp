#include "hbeam/policy/losses.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace hbeam::policy {

namespace {
template <typename Derived>
Index count_active(const Eigen::MatrixBase<Derived>& mask) {
  return (mask.array() != typename Derived::Scalar(0)).count();
}
}  // namespace

template <typename T>
T huber(T e, T delta) noexcept {
  const T a = std::abs(e);
  return a <= delta ? T(0.5) * e * e : delta * (a - T(0.5) * delta);
}

template <typename T>
MaskedMean<T> masked_mean(const Vec<T>& x, const Vec<T>& mask) {
  if (x.size() != mask.size()) throw std::invalid_argument("masked_mean: size mismatch");
  MaskedMean<T> out;
  out.grad = Vec<T>::Zero(x.size());
  const Index active = count_active(mask);
  if (active == 0) return out;
  const T inv = T(1) / static_cast<T>(active);
  for (Index i = 0; i < x.size(); ++i) {
    if (mask(i) == T(0)) continue;
    out.value += x(i) * inv;
    out.grad(i) = inv;
  }
  return out;
}

template <typename T>
PpoSurrogate<T> ppo_surrogate(const Vec<T>& log_prob, const Vec<T>& old_log_prob,
                              const Vec<T>& advantage, const Vec<T>& mask, T clip_eps) {
  const Index n = log_prob.size();
  if (old_log_prob.size() != n || advantage.size() != n || mask.size() != n) {
    throw std::invalid_argument("ppo_surrogate: all inputs must have the same size");
  }
  PpoSurrogate<T> out;
  out.d_log_prob = Vec<T>::Zero(n);
  const Index active = count_active(mask);
  if (active == 0) return out;
  const T inv = T(1) / static_cast<T>(active);
  const T lo = T(1) - clip_eps;
  const T hi = T(1) + clip_eps;
  for (Index i = 0; i < n; ++i) {
    if (mask(i) == T(0)) continue;
    const T log_ratio = log_prob(i) - old_log_prob(i);
    const T r = std::exp(log_ratio);
    const T a = advantage(i);
    const T unclipped = r * a;
    const T clipped = std::clamp(r, lo, hi) * a;
    // min(): where the clipped term is smaller, r lies outside [lo, hi] and its gradient is 0.
    if (unclipped <= clipped) {
      out.loss -= unclipped * inv;
      out.d_log_prob(i) = -unclipped * inv;  // d(r A)/d log_prob = r A
    } else {
      out.loss -= clipped * inv;
    }
    if (r < lo || r > hi) out.clip_fraction += inv;
    out.approx_kl += ((r - T(1)) - log_ratio) * inv;
  }
  return out;
}

template <typename T>
PpoActorLoss<T> ppo_actor_loss(const Vec<T>& log_prob, const Vec<T>& old_log_prob,
                               const Vec<T>& advantage, const Vec<T>& entropy, const Vec<T>& mask,
                               T clip_eps, T entropy_coef) {
  const PpoSurrogate<T> s = ppo_surrogate(log_prob, old_log_prob, advantage, mask, clip_eps);
  const MaskedMean<T> h = masked_mean(entropy, mask);
  PpoActorLoss<T> out;
  out.policy_loss = s.loss;
  out.entropy = h.value;
  out.loss = s.loss - entropy_coef * h.value;
  out.d_log_prob = s.d_log_prob;
  out.d_entropy = -entropy_coef * h.grad;
  out.clip_fraction = s.clip_fraction;
  out.approx_kl = s.approx_kl;
  return out;
}

template <typename T>
ValueLoss<T> value_loss(const Mat<T>& values, const Mat<T>& old_values, const Mat<T>& returns,
                        const Mat<T>& mask, const ValueLossConfig& config) {
  if (old_values.rows() != values.rows() || old_values.cols() != values.cols() ||
      returns.rows() != values.rows() || returns.cols() != values.cols() ||
      mask.rows() != values.rows() || mask.cols() != values.cols()) {
    throw std::invalid_argument("value_loss: all inputs must have the same shape");
  }
  ValueLoss<T> out;
  out.d_values = Mat<T>::Zero(values.rows(), values.cols());
  const Index active = count_active(mask);
  if (active == 0) return out;
  const T inv = T(1) / static_cast<T>(active);
  const T eps = static_cast<T>(config.clip_eps);
  const T delta = static_cast<T>(config.huber_delta);
  const auto f = [&](T e) { return config.huber ? huber(e, delta) : T(0.5) * e * e; };
  const auto df = [&](T e) { return config.huber ? std::clamp(e, -delta, delta) : e; };
  for (Index j = 0; j < values.cols(); ++j) {
    for (Index i = 0; i < values.rows(); ++i) {
      if (mask(i, j) == T(0)) continue;
      const T v = values(i, j);
      const T e_orig = returns(i, j) - v;
      const T f_orig = f(e_orig);
      if (!config.clipped) {
        out.loss += f_orig * inv;
        out.d_values(i, j) = -df(e_orig) * inv;
        continue;
      }
      const T diff = v - old_values(i, j);
      const T e_clip = returns(i, j) - (old_values(i, j) + std::clamp(diff, -eps, eps));
      const T f_clip = f(e_clip);
      if (f_orig >= f_clip) {
        out.loss += f_orig * inv;
        out.d_values(i, j) = -df(e_orig) * inv;
      } else {
        out.loss += f_clip * inv;
        // The clamp passes the gradient on the closed interval, like torch.clamp.
        out.d_values(i, j) = std::abs(diff) <= eps ? -df(e_clip) * inv : T(0);
      }
    }
  }
  return out;
}

#define HBEAM_POLICY_INSTANTIATE(T)                                                        \
  template T huber<T>(T, T) noexcept;                                                      \
  template MaskedMean<T> masked_mean<T>(const Vec<T>&, const Vec<T>&);                     \
  template PpoSurrogate<T> ppo_surrogate<T>(const Vec<T>&, const Vec<T>&, const Vec<T>&,   \
                                            const Vec<T>&, T);                             \
  template PpoActorLoss<T> ppo_actor_loss<T>(const Vec<T>&, const Vec<T>&, const Vec<T>&,  \
                                             const Vec<T>&, const Vec<T>&, T, T);          \
  template ValueLoss<T> value_loss<T>(const Mat<T>&, const Mat<T>&, const Mat<T>&,         \
                                      const Mat<T>&, const ValueLossConfig&);

HBEAM_POLICY_INSTANTIATE(float)
HBEAM_POLICY_INSTANTIATE(double)
#undef HBEAM_POLICY_INSTANTIATE

}  // namespace hbeam::policy
