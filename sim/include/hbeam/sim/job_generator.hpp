#pragma once
/// @file Seeded random jobs with the spec's distribution, identical on every platform.

#include <array>
#include <cstdint>

#include "hbeam/sim/cell_params.hpp"
#include "hbeam/sim/job.hpp"

namespace hbeam::sim {

/// SplitMix64 (Steele, Lea, Flood 2014): expands one seed into a stream of well-mixed words.
class SplitMix64 {
 public:
  /// Starts the sequence at `seed`.
  explicit SplitMix64(std::uint64_t seed) noexcept : state_(seed) {}
  /// The next 64-bit output.
  [[nodiscard]] std::uint64_t next() noexcept;

 private:
  std::uint64_t state_;
};

/// xoshiro256** seeded through SplitMix64: our own generator, so jobs do not depend on the
/// standard library's distributions. The learners' noise uses it too.
class Random {
 public:
  /// A generator whose whole state derives from one 64-bit seed.
  explicit Random(std::uint64_t seed) noexcept;
  /// A generator with the given raw state (not all zero); for reference-vector tests.
  [[nodiscard]] static Random from_state(const std::array<std::uint64_t, 4>& state) noexcept;
  /// The next 64 random bits.
  [[nodiscard]] std::uint64_t next() noexcept;
  /// A double uniform in [0, 1): the top 53 bits times 2^-53, exact on any IEEE-754 machine.
  [[nodiscard]] double uniform() noexcept;
  /// A fair coin.
  [[nodiscard]] bool coin() noexcept { return (next() >> 63) != 0; }

 private:
  Random() noexcept = default;
  std::array<std::uint64_t, 4> s_{};
};

/// Mixes a base seed with two indices into an independent stream seed (SplitMix64 finaliser).
[[nodiscard]] std::uint64_t derive_seed(std::uint64_t seed, std::uint64_t a, std::uint64_t b) noexcept;

/// A random job of `plates` plates: side uniform over {0, 1}, y uniform in [0, L]; a plate closer than
/// min_plate_spacing to one already on its beam is redrawn. Throws ConfigError when it cannot fit.
[[nodiscard]] Job generate_job(std::size_t plates, std::uint64_t seed, const CellParams& params);

/// The evaluator's and trainer's job j of a group of n plates for a base seed.
[[nodiscard]] Job generate_group_job(std::size_t plates, std::size_t index, std::uint64_t seed,
                                     const CellParams& params);

}  // namespace hbeam::sim
