#pragma once

// Seeded PRNG with a portable normal sampler: xoshiro256** seeded through splitmix64, normals
// by Box-Muller. Unlike std::normal_distribution the output is the same with every standard
// library, so initial weights and sampled actions are reproducible across toolchains.

#include <array>
#include <cstdint>

#include "hbeam/sim/job_generator.hpp"

namespace hbeam::policy {

/// SplitMix64: sim's, the one generator family of the project.
using SplitMix64 = sim::SplitMix64;

/// sim's xoshiro256** with a Box-Muller normal sampler on top.
class Rng {
 public:
  /// Seeds the four state words from splitmix64(seed).
  explicit Rng(std::uint64_t seed) noexcept : core_(seed) {}
  /// Uses the given raw state (must not be all zero); for reference-vector tests.
  [[nodiscard]] static Rng from_state(const std::array<std::uint64_t, 4>& state) noexcept {
    return Rng(sim::Random::from_state(state));
  }
  /// Next 64-bit output.
  [[nodiscard]] std::uint64_t next_u64() noexcept { return core_.next(); }
  /// Uniform double in [0, 1) from the top 53 bits.
  [[nodiscard]] double uniform() noexcept { return core_.uniform(); }
  /// Standard normal sample (Box-Muller; the second value of each pair is cached).
  [[nodiscard]] double normal() noexcept;

 private:
  explicit Rng(sim::Random core) noexcept : core_(core) {}
  sim::Random core_;
  double spare_ = 0.0;
  bool has_spare_ = false;
};

}  // namespace hbeam::policy
