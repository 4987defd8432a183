#pragma once
/// @file Where the stations' control steps fall in the master's clock, learned from the state reads,
/// so that each control step reads just after every station stepped and its commands reach the
/// stations well before their next step. A command that lands just after a station's step waits a
/// whole step there, and the plan then waits for that station: with free-running clocks the master's
/// read can sit a millisecond before the stations' step for a whole job (at time scale 1 that cost
/// 8% of the makespan). Industrial masters align their cycle to the slaves' clocks for the same
/// reason (EtherCAT distributed clocks); this does it from the reads alone, with no protocol change.
/// I/O-free: the Cell feeds it reads and asks it when to send the next one.

#include <array>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <optional>

#include "hbeam/sim/cell_state.hpp"

namespace hbeam::daemon {

/// The stations' step instants, each known to lie in an interval that every read narrows.
class StepPhase {
 public:
  using Clock = std::chrono::steady_clock;  ///< the master's clock

  /// For stations that step every `period` of wall time (the cell's dt over the time scale); throws
  /// std::invalid_argument unless the period is positive.
  explicit StepPhase(std::chrono::nanoseconds period);

  /// A read of station i sent at `sent` and answered at `answered`, the station then at step `count`
  /// (its station time over dt). A read that contradicts what is known starts the station afresh
  /// (it restarted, or its clock jumped).
  void observe(std::size_t i, Clock::time_point sent, Clock::time_point answered, std::uint64_t count) noexcept;
  /// Forgets station i (its link went down: it may come back with another clock).
  void forget(std::size_t i) noexcept;
  /// True when every station's step instant is known to within an eighth of a period and they all
  /// fall within half a period of each other (else no read instant suits them all).
  [[nodiscard]] bool known() const noexcept;
  /// When to send the next read to learn more: at the middle of the widest station's interval, half
  /// a period to a period and a half after `now`; nullopt when known() (or nothing was read yet).
  [[nodiscard]] std::optional<Clock::time_point> probe(Clock::time_point now) const noexcept;
  /// The read instant for the control step due at `due`: just after every station's step, at or
  /// before `due` and at least half a period after `now` (else a period later). `due` while not known().
  [[nodiscard]] Clock::time_point align(Clock::time_point due, Clock::time_point now) const noexcept;
  /// How long after the last station's step the aligned read is sent, microseconds (0 unless known()).
  [[nodiscard]] std::int64_t read_after_step_us() const noexcept;
  /// The spread of the stations' step instants plus their uncertainty, microseconds (0 unless known()).
  [[nodiscard]] std::int64_t spread_us() const noexcept;

 private:
  static constexpr std::int64_t kReadDelayDivisor = 4;  // the read this far into what the spread leaves
  [[nodiscard]] std::int64_t read_delay(std::int64_t lo, std::int64_t hi) const noexcept;
  struct Interval {
    bool has = false;
    std::int64_t lo = 0;  // step 0 fell after lo (ns on the master's clock)...
    std::int64_t hi = 0;  // ...and at or before hi
    std::int64_t at = 0;  // when it was last narrowed
  };
  /// The stations' intervals unwrapped next to station 0's, as [lo, hi] of the group; false unless
  /// every station has one.
  [[nodiscard]] bool group(std::int64_t& lo, std::int64_t& hi) const noexcept;
  /// Smallest t' >= t with t' = phase (mod period_).
  [[nodiscard]] std::int64_t next_at_phase(std::int64_t t, std::int64_t phase) const noexcept;

  std::int64_t period_;
  std::array<Interval, sim::kAgentCount> stations_{};
};

}  // namespace hbeam::daemon
