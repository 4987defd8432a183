#pragma once

// Running per-feature mean and (population) variance of the network inputs, merged batch by
// batch with Chan et al.'s parallel formula. The trainer updates it while collecting rollouts;
// it is frozen at inference (the runtime never updates it) and saved in the model file.

#include <stdexcept>

#include "hbeam/policy/types.hpp"

namespace hbeam::policy {

/// Per-feature running mean / variance (statistics kept in double).
class RunningMeanStd {
 public:
  /// Added to the variance before the square root.
  static constexpr double kEpsilon = 1e-8;
  /// Normalised inputs are clipped to [-kClip, kClip].
  static constexpr double kClip = 10.0;

  /// Empty statistics (dimension 0), to be replaced.
  RunningMeanStd() : RunningMeanStd(0) {}
  /// Statistics of `dim` features: count 0, mean 0, variance 1 (identity normalisation).
  explicit RunningMeanStd(Index dim)
      : count_(0.0), mean_(Eigen::VectorXd::Zero(dim)), var_(Eigen::VectorXd::Ones(dim)) {}

  /// Feature count.
  [[nodiscard]] Index dim() const noexcept { return mean_.size(); }
  /// Number of samples merged so far.
  [[nodiscard]] double count() const noexcept { return count_; }
  /// Running mean.
  [[nodiscard]] const Eigen::VectorXd& mean() const noexcept { return mean_; }
  /// Running population variance.
  [[nodiscard]] const Eigen::VectorXd& var() const noexcept { return var_; }

  /// Merges the columns of x (dim x N) whose mask entry is non-zero (all if mask is null).
  template <typename T>
  void update(const MatCRef<T>& x, const Vec<T>* mask = nullptr) {
    if (x.rows() != dim() || (mask != nullptr && mask->size() != x.cols())) {
      throw std::invalid_argument("RunningMeanStd::update: shape mismatch");
    }
    Eigen::VectorXd sum = Eigen::VectorXd::Zero(dim());
    double n = 0.0;
    for (Index j = 0; j < x.cols(); ++j) {
      if (mask != nullptr && (*mask)(j) == T(0)) continue;
      sum += x.col(j).template cast<double>();
      n += 1.0;
    }
    if (n == 0.0) return;
    const Eigen::VectorXd batch_mean = sum / n;
    Eigen::VectorXd m2 = Eigen::VectorXd::Zero(dim());
    for (Index j = 0; j < x.cols(); ++j) {
      if (mask != nullptr && (*mask)(j) == T(0)) continue;
      m2 += (x.col(j).template cast<double>() - batch_mean).cwiseAbs2();
    }
    const double total = count_ + n;
    const Eigen::VectorXd delta = batch_mean - mean_;
    const Eigen::VectorXd merged =
        var_ * count_ + m2 + delta.cwiseAbs2() * (count_ * n / total);
    mean_ += delta * (n / total);
    var_ = merged / total;
    count_ = total;
  }

  /// Replaces the statistics (used when loading a model); sizes must match dim().
  void set_state(double count, const Eigen::VectorXd& mean, const Eigen::VectorXd& var) {
    if (mean.size() != dim() || var.size() != dim() || !(count >= 0.0) ||
        !(var.array() >= 0.0).all()) {
      throw std::invalid_argument("RunningMeanStd::set_state: bad statistics");
    }
    count_ = count;
    mean_ = mean;
    var_ = var;
  }

 private:
  double count_;
  Eigen::VectorXd mean_;
  Eigen::VectorXd var_;
};

}  // namespace hbeam::policy
