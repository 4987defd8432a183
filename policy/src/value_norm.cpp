#include "hbeam/policy/value_norm.hpp"

#include <cmath>

#include "hbeam/policy/networks.hpp"

namespace hbeam::policy {

namespace {
ValueNormState zero_state(const ValueNormConfig& config) {
  if (config.dim < 1 || config.dim > kMaxDim) {
    throw std::invalid_argument("ValueNorm: dim out of range");
  }
  if (!(config.beta > 0.0 && config.beta < 1.0)) {
    throw std::invalid_argument("ValueNorm: beta must lie in (0, 1)");
  }
  if (!(config.epsilon > 0.0 && std::isfinite(config.epsilon))) {
    throw std::invalid_argument("ValueNorm: epsilon must be positive");
  }
  return ValueNormState{config, Eigen::VectorXd::Zero(config.dim),
                        Eigen::VectorXd::Zero(config.dim), Eigen::VectorXd::Zero(config.dim)};
}
}  // namespace

ValueNorm::ValueNorm(const ValueNormConfig& config) : state_(zero_state(config)) {}

ValueNorm::ValueNorm(const ValueNormState& state) : state_(zero_state(state.config)) {
  const Index d = state.config.dim;
  if (state.running_mean.size() != d || state.running_mean_sq.size() != d ||
      state.debiasing_term.size() != d) {
    throw std::invalid_argument("ValueNorm: state vectors must have dim entries");
  }
  if (!state.running_mean.allFinite() || !state.running_mean_sq.allFinite() ||
      !state.debiasing_term.allFinite() || (state.running_mean_sq.array() < 0.0).any() ||
      (state.debiasing_term.array() < 0.0).any() || (state.debiasing_term.array() > 1.0).any()) {
    throw std::invalid_argument("ValueNorm: state values out of range");
  }
  state_ = state;
}

Eigen::VectorXd ValueNorm::mean() const {
  return (state_.running_mean.array() / state_.debiasing_term.array().max(state_.config.epsilon))
      .matrix();
}

Eigen::VectorXd ValueNorm::var() const {
  const Eigen::ArrayXd debias = state_.debiasing_term.array().max(state_.config.epsilon);
  const Eigen::ArrayXd mu = state_.running_mean.array() / debias;
  const Eigen::ArrayXd mean_sq = state_.running_mean_sq.array() / debias;
  return (mean_sq - mu.square()).max(kMinVar).matrix();
}

void ValueNorm::check_rows(Index rows) const {
  if (state_.config.dim != 1 && rows != state_.config.dim) {
    throw std::invalid_argument("ValueNorm: batch rows differ from dim");
  }
}

void ValueNorm::update_row(Index row, double sum, double sum_sq, double count) {
  if (count == 0.0) return;
  const double w = state_.config.per_element_update ? std::pow(state_.config.beta, count)
                                                    : state_.config.beta;
  state_.running_mean(row) = w * state_.running_mean(row) + (1.0 - w) * (sum / count);
  state_.running_mean_sq(row) = w * state_.running_mean_sq(row) + (1.0 - w) * (sum_sq / count);
  state_.debiasing_term(row) = w * state_.debiasing_term(row) + (1.0 - w);
}

}  // namespace hbeam::policy
