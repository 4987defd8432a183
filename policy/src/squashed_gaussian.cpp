#include "hbeam/policy/squashed_gaussian.hpp"

#include <cmath>
#include <numbers>
#include <stdexcept>

namespace hbeam::policy {

template <typename T>
SquashedSample<T> squashed_gaussian_sample(const MatCRef<T>& mean, const Vec<T>& log_std, const MatCRef<T>& eps) {
  if (log_std.size() != mean.rows() || eps.rows() != mean.rows() || eps.cols() != mean.cols()) {
    throw std::invalid_argument("squashed_gaussian_sample: shapes differ");
  }
  const T half_log_2pi = static_cast<T>(0.5 * std::log(2.0 * std::numbers::pi));
  const T log2 = static_cast<T>(std::numbers::ln2);
  SquashedSample<T> s;
  s.action.resize(mean.rows(), mean.cols());
  s.log_prob = Vec<T>::Zero(mean.cols());
  for (Index n = 0; n < mean.cols(); ++n) {
    T lp = T(0);
    for (Index i = 0; i < mean.rows(); ++i) {
      const T e = eps(i, n);
      const T u = mean(i, n) + std::exp(log_std(i)) * e;
      s.action(i, n) = std::tanh(u);
      // softplus(-2u) = log(1 + exp(-2u)), written to stay finite for large |u|.
      const T x = T(-2) * u;
      const T softplus = x > T(0) ? x + std::log1p(std::exp(-x)) : std::log1p(std::exp(x));
      const T log_jacobian = T(2) * (log2 - u - softplus);
      lp += T(-0.5) * e * e - log_std(i) - half_log_2pi - log_jacobian;
    }
    s.log_prob(n) = lp;
  }
  return s;
}

template <typename T>
void squashed_gaussian_backward(const SquashedSample<T>& sample, const Vec<T>& log_std, const MatCRef<T>& eps,
                                const MatCRef<T>& d_action, const Vec<T>& d_log_prob, Mat<T>& d_mean,
                                Vec<T>& d_log_std) {
  const Index a_dim = sample.action.rows();
  const Index n_cols = sample.action.cols();
  if (d_action.rows() != a_dim || d_action.cols() != n_cols || d_log_prob.size() != n_cols ||
      eps.rows() != a_dim || eps.cols() != n_cols || log_std.size() != a_dim) {
    throw std::invalid_argument("squashed_gaussian_backward: shapes differ from the sample");
  }
  d_mean.resize(a_dim, n_cols);
  d_log_std = Vec<T>::Zero(a_dim);
  for (Index n = 0; n < n_cols; ++n) {
    for (Index i = 0; i < a_dim; ++i) {
      const T a = sample.action(i, n);
      // d a / d u = 1 - a^2; d log_prob / d u = 2a (from -log(1 - a^2)); u = mean + std * eps.
      const T d_u = d_action(i, n) * (T(1) - a * a) + d_log_prob(n) * T(2) * a;
      d_mean(i, n) = d_u;
      d_log_std(i) += d_u * std::exp(log_std(i)) * eps(i, n) - d_log_prob(n);
    }
  }
}

template <typename T>
TemperatureLoss<T> temperature_loss(T log_alpha, const Vec<T>& log_prob, const Vec<T>& mask, T target_entropy) {
  if (mask.size() != log_prob.size()) throw std::invalid_argument("temperature_loss: mask size differs");
  const T active = mask.sum();
  TemperatureLoss<T> out;
  if (!(active > T(0))) return out;
  const T mean = (log_prob.array() * mask.array()).sum() / active;
  const T alpha = std::exp(log_alpha);
  out.loss = -alpha * (mean + target_entropy);
  out.d_log_alpha = out.loss;  // d(-e^x c)/dx = -e^x c
  return out;
}

#define HBEAM_SQUASHED_INSTANTIATE(T)                                                                    \
  template SquashedSample<T> squashed_gaussian_sample<T>(const MatCRef<T>&, const Vec<T>&, const MatCRef<T>&); \
  template void squashed_gaussian_backward<T>(const SquashedSample<T>&, const Vec<T>&, const MatCRef<T>&,     \
                                              const MatCRef<T>&, const Vec<T>&, Mat<T>&, Vec<T>&);           \
  template TemperatureLoss<T> temperature_loss<T>(T, const Vec<T>&, const Vec<T>&, T);

HBEAM_SQUASHED_INSTANTIATE(float)
HBEAM_SQUASHED_INSTANTIATE(double)

}  // namespace hbeam::policy
