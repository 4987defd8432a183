#pragma once

// Optimisers over flat parameter vectors (Actor::parameters() / gradients()), with PyTorch's
// update formulas, plus global gradient-norm clipping and a linear learning-rate decay.

#include <cstdint>
#include <span>
#include <vector>

namespace hbeam::policy {

/// Options of RMSprop (torch.optim.RMSprop defaults except eps, which follows MAPPO).
struct RmsPropConfig {
  double lr = 7e-4;     ///< learning rate
  double alpha = 0.99;  ///< smoothing constant of the squared-gradient average
  double eps = 1e-5;    ///< added to sqrt of the average
  double weight_decay = 0.0;  ///< L2 penalty added to the gradient
  /// The learning rate rises linearly over the first warmup_steps steps (0: torch's RMSprop). Without
  /// it the first steps are lr / sqrt(1 - alpha) = 10 lr long, as v starts at 0 and is not debiased.
  std::int64_t warmup_steps = 0;
};

/// torch.optim.RMSprop (not centred, no momentum): v = a v + (1-a) g^2; p -= lr_t g / (sqrt(v)+eps),
/// lr_t = lr min(1, t / warmup_steps).
template <typename T>
class RmsProp {
 public:
  /// Optimiser for `size` parameters.
  RmsProp(std::size_t size, const RmsPropConfig& config = {});
  /// Applies one update; sizes must equal the construction size.
  void step(std::span<T> params, std::span<const T> grads);
  /// Sets the learning rate (for schedules).
  void set_lr(double lr) noexcept { config_.lr = lr; }
  /// Current learning rate.
  [[nodiscard]] double lr() const noexcept { return config_.lr; }
  /// Squared-gradient averages.
  [[nodiscard]] std::span<const T> square_avg() const noexcept { return square_avg_; }
  /// Number of steps taken.
  [[nodiscard]] std::int64_t steps() const noexcept { return t_; }

 private:
  RmsPropConfig config_;
  std::vector<T> square_avg_;
  std::int64_t t_ = 0;
};

/// Options of Adam (torch.optim.Adam defaults).
struct AdamConfig {
  double lr = 1e-3;     ///< learning rate
  double beta1 = 0.9;   ///< first-moment decay
  double beta2 = 0.999;  ///< second-moment decay
  double eps = 1e-8;    ///< added to the bias-corrected sqrt of the second moment
  double weight_decay = 0.0;  ///< L2 penalty added to the gradient (not AdamW)
};

/// torch.optim.Adam: p -= (lr / (1 - b1^t)) m / (sqrt(v) / sqrt(1 - b2^t) + eps).
template <typename T>
class Adam {
 public:
  /// Optimiser for `size` parameters.
  Adam(std::size_t size, const AdamConfig& config = {});
  /// Applies one update; sizes must equal the construction size.
  void step(std::span<T> params, std::span<const T> grads);
  /// Sets the learning rate (for schedules).
  void set_lr(double lr) noexcept { config_.lr = lr; }
  /// Current learning rate.
  [[nodiscard]] double lr() const noexcept { return config_.lr; }
  /// Number of steps taken.
  [[nodiscard]] std::int64_t steps() const noexcept { return t_; }

 private:
  AdamConfig config_;
  std::vector<T> m_;
  std::vector<T> v_;
  std::int64_t t_ = 0;
};

/// Scales grads so that their global L2 norm is at most max_norm (torch's clip_grad_norm_:
/// factor max_norm / (norm + 1e-6) when below 1). Returns the norm before clipping.
template <typename T>
T clip_grad_norm(std::span<T> grads, T max_norm) noexcept;

/// Polyak averaging of target networks: target = tau * source + (1 - tau) * target, elementwise.
/// Throws std::invalid_argument when the sizes differ or tau is outside [0, 1].
template <typename T>
void soft_update(std::span<const T> source, std::span<T> target, T tau);

/// Linear learning-rate decay: lr(u) = initial + (final - initial) * min(u, total) / total.
/// With final = 0 this is MAPPO's update_linear_schedule.
class LinearLrSchedule {
 public:
  /// Decays from `initial` to `final_lr` over `total_updates` (> 0) updates.
  LinearLrSchedule(double initial, double final_lr, std::int64_t total_updates);
  /// Learning rate at update `update` (clamped to [0, total_updates]).
  [[nodiscard]] double at(std::int64_t update) const noexcept;

 private:
  double initial_;
  double final_;
  std::int64_t total_;
};

extern template class RmsProp<float>;
extern template class RmsProp<double>;
extern template class Adam<float>;
extern template class Adam<double>;

}  // namespace hbeam::policy
