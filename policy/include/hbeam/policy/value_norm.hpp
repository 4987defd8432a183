#pragma once

// Value normaliser of the MAPPO reference implementation (onpolicy/utils/valuenorm.py):
// running mean and mean of squares with exponential decay beta, and a debiasing term:
//   w = beta (or beta^batch_size with per_element_update)
//   mean    <- w mean    + (1 - w) batch_mean
//   mean_sq <- w mean_sq + (1 - w) batch_mean_sq
//   debias  <- w debias  + (1 - w)
//   mu = mean / max(debias, eps), var = max(mean_sq / max(debias, eps) - mu^2, 1e-2)
//   normalize(x) = (x - mu) / sqrt(var), denormalize(y) = y sqrt(var) + mu
// Statistics are per row (dim rows; dim = 1 pools every row). Updates take an optional mask
// of the same shape; a row with no active entry in a batch is left unchanged (its debiasing
// term too, which is why it is kept per row).

#include <stdexcept>

#include "hbeam/policy/types.hpp"

namespace hbeam::policy {

/// Options of a ValueNorm.
struct ValueNormConfig {
  Index dim = 1;                    ///< statistics rows (1: one shared scalar statistic)
  double beta = 0.99999;            ///< decay per update
  double epsilon = 1e-5;            ///< floor of the debiasing term
  bool per_element_update = false;  ///< weight = beta^(active entries in the batch)
};

/// Saved state of a ValueNorm.
struct ValueNormState {
  ValueNormConfig config;          ///< options
  Eigen::VectorXd running_mean;    ///< dim
  Eigen::VectorXd running_mean_sq;  ///< dim
  Eigen::VectorXd debiasing_term;  ///< dim
};

/// Running value normaliser (statistics in double).
class ValueNorm {
 public:
  /// Variance floor of the reference implementation.
  static constexpr double kMinVar = 1e-2;

  /// Zero statistics of config.dim rows.
  explicit ValueNorm(const ValueNormConfig& config = {});
  /// Restores a saved state (throws std::invalid_argument if inconsistent).
  explicit ValueNorm(const ValueNormState& state);
  /// Options.
  [[nodiscard]] const ValueNormConfig& config() const noexcept { return state_.config; }
  /// Raw state, for saving.
  [[nodiscard]] const ValueNormState& state() const noexcept { return state_; }
  /// Debiased mean per row.
  [[nodiscard]] Eigen::VectorXd mean() const;
  /// Debiased, floored variance per row.
  [[nodiscard]] Eigen::VectorXd var() const;

  /// Updates with a batch x (dim x N, or any rows if dim = 1); masked entries are skipped.
  template <typename T>
  void update(const Mat<T>& x, const Mat<T>* mask = nullptr);
  /// (x - mu) / sqrt(var), row-wise.
  template <typename T>
  [[nodiscard]] Mat<T> normalize(const Mat<T>& x) const;
  /// y sqrt(var) + mu, row-wise.
  template <typename T>
  [[nodiscard]] Mat<T> denormalize(const Mat<T>& y) const;

 private:
  void check_rows(Index rows) const;
  void update_row(Index row, double sum, double sum_sq, double count);
  [[nodiscard]] Index row_of(Index i) const noexcept { return state_.config.dim == 1 ? 0 : i; }

  ValueNormState state_;
};

template <typename T>
void ValueNorm::update(const Mat<T>& x, const Mat<T>* mask) {
  check_rows(x.rows());
  if (mask != nullptr && (mask->rows() != x.rows() || mask->cols() != x.cols())) {
    throw std::invalid_argument("ValueNorm::update: mask shape differs from the batch");
  }
  const Index dim = state_.config.dim;
  Eigen::VectorXd sum = Eigen::VectorXd::Zero(dim);
  Eigen::VectorXd sum_sq = Eigen::VectorXd::Zero(dim);
  Eigen::VectorXd count = Eigen::VectorXd::Zero(dim);
  for (Index j = 0; j < x.cols(); ++j) {
    for (Index i = 0; i < x.rows(); ++i) {
      if (mask != nullptr && (*mask)(i, j) == T(0)) continue;
      const auto v = static_cast<double>(x(i, j));
      sum(row_of(i)) += v;
      sum_sq(row_of(i)) += v * v;
      count(row_of(i)) += 1.0;
    }
  }
  for (Index r = 0; r < dim; ++r) update_row(r, sum(r), sum_sq(r), count(r));
}

template <typename T>
Mat<T> ValueNorm::normalize(const Mat<T>& x) const {
  check_rows(x.rows());
  const Eigen::VectorXd mu = mean();
  const Eigen::VectorXd sd = var().cwiseSqrt();
  Mat<T> out(x.rows(), x.cols());
  for (Index j = 0; j < x.cols(); ++j) {
    for (Index i = 0; i < x.rows(); ++i) {
      out(i, j) = static_cast<T>((static_cast<double>(x(i, j)) - mu(row_of(i))) / sd(row_of(i)));
    }
  }
  return out;
}

template <typename T>
Mat<T> ValueNorm::denormalize(const Mat<T>& y) const {
  check_rows(y.rows());
  const Eigen::VectorXd mu = mean();
  const Eigen::VectorXd sd = var().cwiseSqrt();
  Mat<T> out(y.rows(), y.cols());
  for (Index j = 0; j < y.cols(); ++j) {
    for (Index i = 0; i < y.rows(); ++i) {
      out(i, j) = static_cast<T>(static_cast<double>(y(i, j)) * sd(row_of(i)) + mu(row_of(i)));
    }
  }
  return out;
}

}  // namespace hbeam::policy
