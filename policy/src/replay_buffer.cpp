#include "hbeam/policy/replay_buffer.hpp"

#include <stdexcept>
#include <string>

namespace hbeam::policy {

ReplayBuffer::ReplayBuffer(Index capacity, Index obs_dim, Index agents)
    : capacity_(capacity), obs_dim_(obs_dim), agents_(agents) {
  if (capacity < 1 || obs_dim < 1 || agents < 1) {
    throw std::invalid_argument("ReplayBuffer: capacity, obs_dim and agents must be positive");
  }
  obs_.setZero(obs_dim, capacity);
  next_obs_.setZero(obs_dim, capacity);
  actions_.setZero(agents, capacity);
  active_.setZero(agents, capacity);
  next_active_.setZero(agents, capacity);
  reward_.setZero(capacity);
  terminal_.setZero(capacity);
}

void ReplayBuffer::add(std::span<const float> obs, std::span<const float> actions, std::span<const float> active,
                       float reward, std::span<const float> next_obs, std::span<const float> next_active,
                       bool terminal) {
  const auto od = static_cast<std::size_t>(obs_dim_);
  const auto ad = static_cast<std::size_t>(agents_);
  if (obs.size() != od || next_obs.size() != od || actions.size() != ad || active.size() != ad ||
      next_active.size() != ad) {
    throw std::invalid_argument("ReplayBuffer::add: expected " + std::to_string(od) + " observation and " +
                                std::to_string(ad) + " agent values");
  }
  const Index j = next_;
  obs_.col(j) = ConstVecMap<float>(obs.data(), obs_dim_);
  next_obs_.col(j) = ConstVecMap<float>(next_obs.data(), obs_dim_);
  actions_.col(j) = ConstVecMap<float>(actions.data(), agents_);
  active_.col(j) = ConstVecMap<float>(active.data(), agents_);
  next_active_.col(j) = ConstVecMap<float>(next_active.data(), agents_);
  reward_(j) = reward;
  terminal_(j) = terminal ? 1.0f : 0.0f;
  next_ = (next_ + 1) % capacity_;
  if (size_ < capacity_) ++size_;
  ++added_;
}

void ReplayBuffer::sample(Index batch, Rng& rng, ReplayBatch& out) const {
  if (size_ == 0) throw std::logic_error("ReplayBuffer::sample: the buffer is empty");
  if (batch < 1) throw std::invalid_argument("ReplayBuffer::sample: batch must be positive");
  out.obs.resize(obs_dim_, batch);
  out.next_obs.resize(obs_dim_, batch);
  out.actions.resize(agents_, batch);
  out.active.resize(agents_, batch);
  out.next_active.resize(agents_, batch);
  out.reward.resize(batch);
  out.terminal.resize(batch);
  out.index.resize(static_cast<std::size_t>(batch));
  for (Index b = 0; b < batch; ++b) {
    const auto j = static_cast<Index>(rng.next_u64() % static_cast<std::uint64_t>(size_));
    out.index[static_cast<std::size_t>(b)] = j;
    out.obs.col(b) = obs_.col(j);
    out.next_obs.col(b) = next_obs_.col(j);
    out.actions.col(b) = actions_.col(j);
    out.active.col(b) = active_.col(j);
    out.next_active.col(b) = next_active_.col(j);
    out.reward(b) = reward_(j);
    out.terminal(b) = terminal_(j);
  }
}

}  // namespace hbeam::policy
