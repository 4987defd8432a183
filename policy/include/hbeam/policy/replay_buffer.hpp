#pragma once
/// @file Experience replay of the off-policy learners: a fixed-capacity ring of joint transitions
/// (every agent's observation, action and active mask, the shared reward, the next observations and
/// masks, whether the episode terminated), sampled uniformly. The oldest transition is overwritten
/// once it is full. Storage is allocated once, at construction.

#include <cstdint>
#include <span>
#include <vector>

#include "hbeam/policy/rng.hpp"
#include "hbeam/policy/types.hpp"

namespace hbeam::policy {

/// A sampled mini-batch, one column per transition.
struct ReplayBatch {
  Mat<float> obs;          ///< obs_dim x B
  Mat<float> actions;      ///< agents x B (0 where the agent was inactive)
  Mat<float> active;       ///< agents x B
  Vec<float> reward;       ///< B
  Mat<float> next_obs;     ///< obs_dim x B
  Mat<float> next_active;  ///< agents x B
  Vec<float> terminal;     ///< B: 1 where the episode ended without a bootstrap (not a time-out)
  std::vector<Index> index;  ///< ring slot of each column
};

/// Ring buffer of joint transitions.
class ReplayBuffer {
 public:
  /// Room for `capacity` transitions of obs_dim observation values and `agents` agents; throws
  /// std::invalid_argument on a non-positive size.
  ReplayBuffer(Index capacity, Index obs_dim, Index agents);
  /// Stores one transition (spans of obs_dim, agents, agents, obs_dim, agents values; throws
  /// std::invalid_argument on another size), overwriting the oldest when full.
  void add(std::span<const float> obs, std::span<const float> actions, std::span<const float> active,
           float reward, std::span<const float> next_obs, std::span<const float> next_active, bool terminal);
  /// Transitions held.
  [[nodiscard]] Index size() const noexcept { return size_; }
  /// Most transitions held.
  [[nodiscard]] Index capacity() const noexcept { return capacity_; }
  /// Transitions added in all (counting the overwritten ones).
  [[nodiscard]] std::int64_t added() const noexcept { return added_; }
  /// Fills `out` with `batch` transitions drawn uniformly with replacement; throws std::logic_error when
  /// the buffer is empty.
  void sample(Index batch, Rng& rng, ReplayBatch& out) const;

 private:
  Index capacity_;
  Index obs_dim_;
  Index agents_;
  Index size_ = 0;
  Index next_ = 0;
  std::int64_t added_ = 0;
  Mat<float> obs_, actions_, active_, next_obs_, next_active_;
  Vec<float> reward_, terminal_;
};

}  // namespace hbeam::policy
