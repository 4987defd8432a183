#include "hbeam/sim/job_generator.hpp"

#include <cmath>

#include "hbeam/sim/cell_rules.hpp"

namespace hbeam::sim {
namespace {

constexpr std::uint64_t rotl(std::uint64_t x, int k) noexcept {
  return (x << k) | (x >> (64 - k));
}

// Redraws per plate before giving up: 16 plates block at most 6.4 m of an 8 m beam.
constexpr int kMaxDraws = 100000;

}  // namespace

std::uint64_t SplitMix64::next() noexcept {
  std::uint64_t z = (state_ += 0x9E3779B97F4A7C15ULL);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

Random::Random(std::uint64_t seed) noexcept {
  SplitMix64 mix(seed);
  for (auto& word : s_) word = mix.next();
}

Random Random::from_state(const std::array<std::uint64_t, 4>& state) noexcept {
  Random random;
  random.s_ = state;
  return random;
}

std::uint64_t Random::next() noexcept {
  const std::uint64_t result = rotl(s_[1] * 5, 7) * 9;
  const std::uint64_t t = s_[1] << 17;
  s_[2] ^= s_[0];
  s_[3] ^= s_[1];
  s_[1] ^= s_[2];
  s_[0] ^= s_[3];
  s_[2] ^= t;
  s_[3] = rotl(s_[3], 45);
  return result;
}

double Random::uniform() noexcept {
  return static_cast<double>(next() >> 11) * 0x1.0p-53;
}

std::uint64_t derive_seed(std::uint64_t seed, std::uint64_t a, std::uint64_t b) noexcept {
  const std::uint64_t first = SplitMix64(seed).next();
  const std::uint64_t second = SplitMix64(first ^ (a * 0xD1B54A32D192ED03ULL)).next();
  return SplitMix64(second ^ (b * 0x8CB92BA72F3D8DD7ULL)).next();
}

Job generate_job(std::size_t plates, std::uint64_t seed, const CellParams& params) {
  if (plates == 0 || plates > static_cast<std::size_t>(params.max_plates)) {
    throw ConfigError("a random job needs 1 to " + std::to_string(params.max_plates) + " plates (asked for " +
                      std::to_string(plates) + ")");
  }
  Random random(seed);
  Job job;
  for (std::size_t i = 0; i < plates; ++i) {
    bool placed = false;
    for (int draw = 0; draw < kMaxDraws && !placed; ++draw) {
      const Plate candidate{random.coin() ? 1 : 0, random.uniform() * params.beam_length};
      placed = true;
      for (const Plate& other : job.plates()) {
        if (other.side == candidate.side &&
            std::abs(other.y - candidate.y) < params.min_plate_spacing - kTolerance) {
          placed = false;
          break;
        }
      }
      if (placed) job.push_back(candidate);
    }
    if (!placed)
      throw ConfigError("cannot place " + std::to_string(plates) + " plates at the configured spacing");
  }
  return job;
}

Job generate_group_job(std::size_t plates, std::size_t index, std::uint64_t seed, const CellParams& params) {
  return generate_job(plates, derive_seed(seed, plates, index), params);
}

}  // namespace hbeam::sim
