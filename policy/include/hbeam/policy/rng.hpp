#pragma once

// Seeded PRNG with a portable normal sampler: xoshiro256** seeded through splitmix64, normals
// by Box-Muller. Unlike std::normal_distribution the output is the same with every standard
// library, so initial weights and sampled actions are reproducible across toolchains.

#include <array>
#include <cstdint>

namespace hbeam::policy {

/// splitmix64 (Steele, Lea, Flood 2014): used to expand one seed into a xoshiro state.
class SplitMix64 {
 public:
  /// Starts the sequence at `seed`.
  explicit SplitMix64(std::uint64_t seed) noexcept : state_(seed) {}
  /// Next 64-bit output.
  [[nodiscard]] std::uint64_t next() noexcept;

 private:
  std::uint64_t state_;
};

/// xoshiro256** 1.0 (Blackman, Vigna) with uniform and Box-Muller normal helpers.
class Rng {
 public:
  /// Seeds the four state words from splitmix64(seed).
  explicit Rng(std::uint64_t seed) noexcept;
  /// Uses the given raw state (must not be all zero); for reference-vector tests.
  [[nodiscard]] static Rng from_state(const std::array<std::uint64_t, 4>& state) noexcept;
  /// Next 64-bit output.
  [[nodiscard]] std::uint64_t next_u64() noexcept;
  /// Uniform double in [0, 1) from the top 53 bits.
  [[nodiscard]] double uniform() noexcept;
  /// Standard normal sample (Box-Muller; the second value of each pair is cached).
  [[nodiscard]] double normal() noexcept;

 private:
  Rng() noexcept = default;
  std::array<std::uint64_t, 4> s_{};
  double spare_ = 0.0;
  bool has_spare_ = false;
};

}  // namespace hbeam::policy
