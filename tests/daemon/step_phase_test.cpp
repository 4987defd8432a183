// StepPhase without I/O: five simulated stations stepping on their own clocks, read by a master
// that ticks where StepPhase says; it must learn their step instants in a few reads and then read
// just after them, leaving most of the period for the commands.
#include "hbeam/daemon/step_phase.hpp"

#include <gtest/gtest.h>

#include <random>
#include <stdexcept>

namespace hbeam::daemon {
namespace {

using namespace std::chrono_literals;
using Clock = StepPhase::Clock;

constexpr std::int64_t kPeriodNs = 5'000'000;  // time scale 20

struct Stations {
  std::array<std::int64_t, sim::kAgentCount> step0{};  // each station's step 0, ns on the master's clock
  /// The step station i has done by time t (ns).
  [[nodiscard]] std::uint64_t count(std::size_t i, std::int64_t t) const {
    const std::int64_t d = t - step0[i];
    return d < 0 ? 0 : static_cast<std::uint64_t>(d / kPeriodNs);
  }
};

Clock::time_point at(std::int64_t ns) { return Clock::time_point(std::chrono::nanoseconds(ns)); }
std::int64_t ns_of(Clock::time_point t) {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(t.time_since_epoch()).count();
}

// One read of every station at t with a round trip of 50-400 us (answered half-way).
void read_all(StepPhase& phase, const Stations& st, std::int64_t t, std::mt19937& rng) {
  std::uniform_int_distribution<std::int64_t> rtt(50'000, 400'000);
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
    const std::int64_t r = rtt(rng);
    phase.observe(i, at(t), at(t + r), st.count(i, t + r / 2));
  }
}

// The master's loop: probe while the phase is unknown, then aligned ticks; returns the reads taken
// until known (or -1), and checks every aligned read afterwards.
int run_master(const Stations& st, std::int64_t start, std::uint32_t seed, int aligned_ticks) {
  StepPhase phase{std::chrono::nanoseconds(kPeriodNs)};
  std::mt19937 rng(seed);
  std::int64_t t = start;
  int learned_after = -1;
  for (int k = 0; k < 40 && learned_after < 0; ++k) {
    read_all(phase, st, t, rng);
    if (phase.known()) learned_after = k + 1;
    const auto probe = phase.probe(at(t));
    const std::int64_t next = probe ? ns_of(*probe) : t + kPeriodNs;
    EXPECT_GE(next - t, kPeriodNs / 2) << "a probe came before the previous read could be answered";
    EXPECT_LE(next - t, 3 * kPeriodNs / 2) << "a probe left the stations' watchdogs too long";
    t = next;
  }
  if (learned_after < 0) return -1;
  std::int64_t due = t + kPeriodNs;
  for (int k = 0; k < aligned_ticks; ++k) {
    const std::int64_t read = ns_of(phase.align(at(due), at(due - kPeriodNs)));
    for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
      // Since station i's last step, and until its next one.
      const std::int64_t since = ((read - st.step0[i]) % kPeriodNs + kPeriodNs) % kPeriodNs;
      EXPECT_GE(since, kPeriodNs / 10) << "read too soon after station " << i << "'s step";
      EXPECT_LE(since, kPeriodNs / 2) << "read leaves less than half a period before station " << i
                                      << "'s next step";
    }
    read_all(phase, st, read, rng);
    due = read + kPeriodNs;
  }
  return learned_after;
}

TEST(StepPhase, LearnsTheStepsInAFewReadsThenReadsJustAfterThem) {
  std::mt19937 rng(7);
  std::uniform_int_distribution<std::int64_t> base(0, kPeriodNs - 1);
  std::uniform_int_distribution<std::int64_t> spread(0, 1'000'000);
  for (std::uint32_t trial = 0; trial < 50; ++trial) {
    Stations st;
    const std::int64_t b = 1'000'000'000 + base(rng);
    for (auto& s : st.step0) s = b + spread(rng);
    const int n = run_master(st, 1'000'000'000 + 37 * kPeriodNs + base(rng), trial, 200);
    ASSERT_GT(n, 0) << "trial " << trial << ": never learned the steps";
    EXPECT_LE(n, 20) << "trial " << trial;  // 100 ms at time scale 20
  }
}

TEST(StepPhase, TheWorstStartReadingJustBeforeTheStepsIsCorrected) {
  // The master's first read 1 ms before the stations step: the case that cost 8% at time scale 1.
  Stations st;
  for (auto& s : st.step0) s = 2'000'000'000;
  EXPECT_GT(run_master(st, 2'000'000'000 + 100 * kPeriodNs - 1'000'000, 3, 200), 0);
}

TEST(StepPhase, NotKnownUntilEveryStationIsReadAndWhenTheyAreTooFarApart) {
  StepPhase phase{std::chrono::nanoseconds(kPeriodNs)};
  std::mt19937 rng(1);
  Stations st;
  st.step0 = {0, 0, 2'500'000, 0, 0};  // W2 steps half a period after the others
  EXPECT_FALSE(phase.known());
  EXPECT_FALSE(phase.probe(at(0)).has_value()) << "nothing read: no probe";
  std::int64_t t = 1'000'000'000;
  for (int k = 0; k < 40; ++k) {
    read_all(phase, st, t, rng);
    const auto probe = phase.probe(at(t));
    t = probe ? ns_of(*probe) : t + kPeriodNs;
  }
  EXPECT_FALSE(phase.known()) << "no read instant suits stations half a period apart";
  EXPECT_EQ(ns_of(phase.align(at(t), at(t - kPeriodNs))), t) << "not known: the tick stays where it was due";
  EXPECT_EQ(phase.read_after_step_us(), 0);
}

TEST(StepPhase, ARestartedStationStartsAfreshAndAForgottenOneIsUnknown) {
  StepPhase phase{std::chrono::nanoseconds(kPeriodNs)};
  std::mt19937 rng(2);
  Stations st;
  for (auto& s : st.step0) s = 500'000'000;
  std::int64_t t = 1'000'000'000;
  for (int k = 0; k < 40 && !phase.known(); ++k) {
    read_all(phase, st, t, rng);
    const auto probe = phase.probe(at(t));
    t = probe ? ns_of(*probe) : t + kPeriodNs;
  }
  ASSERT_TRUE(phase.known());
  EXPECT_GT(phase.read_after_step_us(), 0);
  // W3 restarts 1.7 ms out of step with the rest, its clock from 0: the old interval is dropped.
  st.step0[3] = t + 1'700'000;
  read_all(phase, st, t + 3 * kPeriodNs, rng);
  EXPECT_FALSE(phase.known());
  phase.forget(1);
  EXPECT_FALSE(phase.known());
}

TEST(StepPhase, ANonPositivePeriodIsAConfigurationError) {
  EXPECT_THROW(StepPhase(std::chrono::nanoseconds(0)), std::invalid_argument);
}

}  // namespace
}  // namespace hbeam::daemon
