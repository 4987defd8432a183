#include "hbeam/policy/q_network.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "hbeam/policy/init.hpp"
#include "hbeam/policy/networks.hpp"

namespace hbeam::policy {

void QNetworkConfig::validate() const {
  auto require = [](bool ok, const std::string& what) {
    if (!ok) throw std::invalid_argument("QNetworkConfig: " + what);
  };
  require(input_dim >= 1 && input_dim <= kMaxDim, "input_dim must be in [1, " + std::to_string(kMaxDim) + "]");
  require(!hidden.empty() && static_cast<Index>(hidden.size()) <= kMaxLayers,
          "hidden must list 1.." + std::to_string(kMaxLayers) + " layer widths");
  for (const Index w : hidden) {
    require(w >= 1 && w <= kMaxDim, "hidden width must be in [1, " + std::to_string(kMaxDim) + "]");
  }
}

namespace {
const QNetworkConfig& validated(const QNetworkConfig& c) {
  c.validate();
  return c;
}
}  // namespace

template <typename T>
QNetwork<T>::QNetwork(const QNetworkConfig& config, std::uint64_t seed)
    : config_(validated(config)), stats_(config.input_dim) {
  Index prev = config_.input_dim;
  for (const Index w : config_.hidden) {
    layers_.emplace_back(prev, w);
    prev = w;
  }
  layers_.emplace_back(prev, 1);
  Index n = 0;
  for (const auto& l : layers_) n += l.parameter_count();
  params_.assign(static_cast<std::size_t>(n), T(0));
  grads_.assign(static_cast<std::size_t>(n), T(0));
  Index offset = 0;
  Rng rng(seed);
  for (std::size_t l = 0; l < layers_.size(); ++l) {
    layers_[l].bind(params_.data() + offset, grads_.data() + offset);
    offset += layers_[l].parameter_count();
    const bool last = l + 1 == layers_.size();
    layers_[l].init_orthogonal(rng, last ? 1.0 : activation_gain(Activation::relu));
  }
  in_.resize(layers_.size());
  refresh_normalizer();
}

template <typename T>
void QNetwork<T>::zero_grad() noexcept {
  std::fill(grads_.begin(), grads_.end(), T(0));
}

template <typename T>
void QNetwork<T>::set_input_stats(const RunningMeanStd& stats) {
  if (stats.dim() != config_.input_dim) throw std::invalid_argument("QNetwork: statistics of another size");
  stats_ = stats;
  refresh_normalizer();
}

template <typename T>
void QNetwork<T>::update_input_stats(const MatCRef<T>& x) {
  stats_.update(x);
  refresh_normalizer();
}

template <typename T>
void QNetwork<T>::refresh_normalizer() {
  mean_ = stats_.mean().template cast<T>();
  inv_std_ = (stats_.var().array() + RunningMeanStd::kEpsilon).rsqrt().matrix().template cast<T>();
}

template <typename T>
const Mat<T>& QNetwork<T>::forward(const MatCRef<T>& x) {
  if (x.rows() != config_.input_dim) throw std::invalid_argument("QNetwork::forward: x must be input_dim x N");
  in_[0] = ((x.colwise() - mean_).array().colwise() * inv_std_.array()).matrix();
  for (std::size_t l = 0; l < layers_.size(); ++l) {
    Mat<T>& y = l + 1 < layers_.size() ? in_[l + 1] : out_;
    layers_[l].forward(in_[l], y);
    if (l + 1 < layers_.size()) y = y.cwiseMax(T(0));
  }
  return out_;
}

template <typename T>
void QNetwork<T>::backward(const MatCRef<T>& d_q, Mat<T>* d_x) {
  if (d_q.rows() != 1 || d_q.cols() != out_.cols()) {
    throw std::invalid_argument("QNetwork::backward: d_q must be 1 x N of the last forward");
  }
  Mat<T> d = d_q;
  Mat<T> d_in;
  for (std::size_t l = layers_.size(); l-- > 0;) {
    const bool need_input = l > 0 || d_x != nullptr;
    layers_[l].backward(in_[l], d, need_input ? &d_in : nullptr);
    if (l > 0) {
      // ReLU: in_[l] is the activation output of layer l - 1.
      d = (in_[l].array() > T(0)).select(d_in, T(0));
    }
  }
  if (d_x != nullptr) *d_x = (d_in.array().colwise() * inv_std_.array()).matrix();
}

template class QNetwork<float>;
template class QNetwork<double>;

}  // namespace hbeam::policy
