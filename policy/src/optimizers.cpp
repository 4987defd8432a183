#include "hbeam/policy/optimizers.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace hbeam::policy {

namespace {
template <typename T>
void check_sizes(std::size_t expected, std::span<T> params, std::span<const T> grads) {
  if (params.size() != expected || grads.size() != expected) {
    throw std::invalid_argument("optimizer step: parameter/gradient size mismatch");
  }
}
}  // namespace

template <typename T>
RmsProp<T>::RmsProp(std::size_t size, const RmsPropConfig& config)
    : config_(config), square_avg_(size, T(0)) {
  if (!(config.alpha >= 0.0 && config.alpha < 1.0) || !(config.eps > 0.0) || config.warmup_steps < 0) {
    throw std::invalid_argument("RmsProp: alpha must lie in [0, 1), eps be positive and warmup_steps >= 0");
  }
}

template <typename T>
void RmsProp<T>::step(std::span<T> params, std::span<const T> grads) {
  check_sizes(square_avg_.size(), params, grads);
  ++t_;
  const double warm = config_.warmup_steps > 0
                          ? std::min(1.0, static_cast<double>(t_) / static_cast<double>(config_.warmup_steps))
                          : 1.0;
  const auto alpha = static_cast<T>(config_.alpha);
  const auto one_minus_alpha = static_cast<T>(1.0 - config_.alpha);
  const auto eps = static_cast<T>(config_.eps);
  const auto lr = static_cast<T>(config_.lr * warm);
  const auto wd = static_cast<T>(config_.weight_decay);
  for (std::size_t i = 0; i < params.size(); ++i) {
    const T g = grads[i] + wd * params[i];
    square_avg_[i] = alpha * square_avg_[i] + one_minus_alpha * g * g;
    params[i] -= lr * g / (std::sqrt(square_avg_[i]) + eps);
  }
}

template <typename T>
Adam<T>::Adam(std::size_t size, const AdamConfig& config)
    : config_(config), m_(size, T(0)), v_(size, T(0)) {
  if (!(config.beta1 >= 0.0 && config.beta1 < 1.0) || !(config.beta2 >= 0.0 && config.beta2 < 1.0) ||
      !(config.eps > 0.0)) {
    throw std::invalid_argument("Adam: betas must lie in [0, 1) and eps be positive");
  }
}

template <typename T>
void Adam<T>::step(std::span<T> params, std::span<const T> grads) {
  check_sizes(m_.size(), params, grads);
  ++t_;
  const double t = static_cast<double>(t_);
  const auto bias1 = 1.0 - std::pow(config_.beta1, t);
  const auto bias2 = 1.0 - std::pow(config_.beta2, t);
  const auto step_size = static_cast<T>(config_.lr / bias1);
  const auto sqrt_bias2 = static_cast<T>(std::sqrt(bias2));
  const auto b1 = static_cast<T>(config_.beta1);
  const auto b2 = static_cast<T>(config_.beta2);
  const auto one_minus_b1 = static_cast<T>(1.0 - config_.beta1);
  const auto one_minus_b2 = static_cast<T>(1.0 - config_.beta2);
  const auto eps = static_cast<T>(config_.eps);
  const auto wd = static_cast<T>(config_.weight_decay);
  for (std::size_t i = 0; i < params.size(); ++i) {
    const T g = grads[i] + wd * params[i];
    m_[i] = b1 * m_[i] + one_minus_b1 * g;
    v_[i] = b2 * v_[i] + one_minus_b2 * g * g;
    params[i] -= step_size * m_[i] / (std::sqrt(v_[i]) / sqrt_bias2 + eps);
  }
}

template <typename T>
T clip_grad_norm(std::span<T> grads, T max_norm) noexcept {
  // Accumulate in double: float sums over ~1e5 parameters lose digits.
  double sum = 0.0;
  for (const T g : grads) sum += static_cast<double>(g) * static_cast<double>(g);
  const double norm = std::sqrt(sum);
  const double coef = static_cast<double>(max_norm) / (norm + 1e-6);
  if (coef < 1.0) {
    const auto c = static_cast<T>(coef);
    for (T& g : grads) g *= c;
  }
  return static_cast<T>(norm);
}

template <typename T>
void soft_update(std::span<const T> source, std::span<T> target, T tau) {
  if (source.size() != target.size()) throw std::invalid_argument("soft_update: sizes differ");
  if (!(tau >= T(0) && tau <= T(1))) throw std::invalid_argument("soft_update: tau must be in [0, 1]");
  for (std::size_t i = 0; i < source.size(); ++i) target[i] += tau * (source[i] - target[i]);
}

LinearLrSchedule::LinearLrSchedule(double initial, double final_lr, std::int64_t total_updates)
    : initial_(initial), final_(final_lr), total_(total_updates) {
  if (total_updates <= 0) throw std::invalid_argument("LinearLrSchedule: total_updates must be > 0");
}

double LinearLrSchedule::at(std::int64_t update) const noexcept {
  const std::int64_t u = std::clamp<std::int64_t>(update, 0, total_);
  return initial_ + (final_ - initial_) * (static_cast<double>(u) / static_cast<double>(total_));
}

template class RmsProp<float>;
template class RmsProp<double>;
template class Adam<float>;
template class Adam<double>;
template float clip_grad_norm<float>(std::span<float>, float) noexcept;
template double clip_grad_norm<double>(std::span<double>, double) noexcept;
template void soft_update<float>(std::span<const float>, std::span<float>, float);
template void soft_update<double>(std::span<const double>, std::span<double>, double);

}  // namespace hbeam::policy
