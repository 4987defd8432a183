#pragma once
/// @file Seeded random jobs with the spec's distribution, identical on every platform.

#include <cstdint>

#include "hbeam/sim/cell_params.hpp"
#include "hbeam/sim/job.hpp"

namespace hbeam::sim {

/// xoshiro256** seeded through SplitMix64: our own generator, so jobs do not depend on the
/// standard library's distributions.
class Random {
 public:
  /// A generator whose whole state derives from one 64-bit seed.
  explicit Random(std::uint64_t seed) noexcept;
  /// The next 64 random bits.
  [[nodiscard]] std::uint64_t next() noexcept;
  /// A double uniform in [0, 1): the top 53 bits times 2^-53, exact on any IEEE-754 machine.
  [[nodiscard]] double uniform() noexcept;
  /// A fair coin.
  [[nodiscard]] bool coin() noexcept { return (next() >> 63) != 0; }

 private:
  std::uint64_t s_[4];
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
