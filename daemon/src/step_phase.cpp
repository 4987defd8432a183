#include "hbeam/daemon/step_phase.hpp"

#include <algorithm>
#include <stdexcept>

namespace hbeam::daemon {

namespace {

std::int64_t ns(StepPhase::Clock::time_point t) noexcept {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(t.time_since_epoch()).count();
}

StepPhase::Clock::time_point at_ns(std::int64_t t) noexcept {
  return StepPhase::Clock::time_point(std::chrono::duration_cast<StepPhase::Clock::duration>(std::chrono::nanoseconds(t)));
}

constexpr std::int64_t kDriftDivisor = 10000;  // a station's clock may drift 100 ppm from the master's

}  // namespace

StepPhase::StepPhase(std::chrono::nanoseconds period) : period_(period.count()) {
  if (period_ <= 0) throw std::invalid_argument("StepPhase: the step period must be positive");
}

void StepPhase::observe(std::size_t i, Clock::time_point sent, Clock::time_point answered,
                        std::uint64_t count) noexcept {
  if (i >= stations_.size() || answered < sent) return;
  // Step `count` was done when the station answered, step count+1 not yet when the read was sent:
  // step 0 fell in (sent - (count+1) P, answered - count P].
  const auto steps = static_cast<std::int64_t>(count);
  if (steps > INT64_MAX / period_ / 2) return;
  const std::int64_t lo = ns(sent) - (steps + 1) * period_;
  const std::int64_t hi = ns(answered) - steps * period_;
  Interval& s = stations_[i];
  if (s.has) {
    const std::int64_t widen = (ns(answered) - s.at) / kDriftDivisor;
    const std::int64_t nlo = std::max(s.lo - widen, lo);
    const std::int64_t nhi = std::min(s.hi + widen, hi);
    if (nlo < nhi) {
      s.lo = nlo;
      s.hi = nhi;
      s.at = ns(answered);
      return;
    }
  }
  s = Interval{true, lo, hi, ns(answered)};  // first read, or one that contradicts the past: afresh
}

void StepPhase::forget(std::size_t i) noexcept {
  if (i < stations_.size()) stations_[i] = Interval{};
}

bool StepPhase::group(std::int64_t& lo, std::int64_t& hi) const noexcept {
  if (!stations_[0].has) return false;
  const std::int64_t ref = stations_[0].lo + (stations_[0].hi - stations_[0].lo) / 2;
  lo = INT64_MAX;
  hi = INT64_MIN;
  for (const Interval& s : stations_) {
    if (!s.has) return false;
    // The same instant modulo the period, taken next to station 0's.
    const std::int64_t mid = s.lo + (s.hi - s.lo) / 2;
    const std::int64_t d = mid - ref;
    const std::int64_t k = (d >= 0 ? d + period_ / 2 : d - period_ / 2) / period_;
    lo = std::min(lo, s.lo - k * period_);
    hi = std::max(hi, s.hi - k * period_);
  }
  return true;
}

bool StepPhase::known() const noexcept {
  std::int64_t lo = 0;
  std::int64_t hi = 0;
  if (!group(lo, hi)) return false;
  for (const Interval& s : stations_)
    if (s.hi - s.lo > period_ / 8) return false;
  return hi - lo <= period_ / 2;
}

std::int64_t StepPhase::next_at_phase(std::int64_t t, std::int64_t phase) const noexcept {
  const std::int64_t r = ((t - phase) % period_ + period_) % period_;
  return r == 0 ? t : t + (period_ - r);
}

std::optional<StepPhase::Clock::time_point> StepPhase::probe(Clock::time_point now) const noexcept {
  const Interval* widest = nullptr;
  for (const Interval& s : stations_)
    if (s.has && (widest == nullptr || s.hi - s.lo > widest->hi - widest->lo)) widest = &s;
  if (widest == nullptr || widest->hi - widest->lo <= period_ / 8) return std::nullopt;
  // A read sent at the middle of the interval halves it, whichever step it finds.
  const std::int64_t mid = widest->lo + (widest->hi - widest->lo) / 2;
  return at_ns(next_at_phase(ns(now) + period_ / 2, mid));
}

std::int64_t StepPhase::read_delay(std::int64_t lo, std::int64_t hi) const noexcept {
  // After the last station's step by a quarter of what is left of the period (a station's timer
  // may fire late), which leaves three quarters for the read, the decision and the commands. Half
  // measured no better (0.19-0.22% against the prediction in two live-pace runs at time scale 20, a
  // quarter 0.16-0.37% in four) and left the earliest station less than half a period.
  return (period_ - (hi - lo)) / kReadDelayDivisor;
}

StepPhase::Clock::time_point StepPhase::align(Clock::time_point due, Clock::time_point now) const noexcept {
  if (!known()) return due;
  std::int64_t lo = 0;
  std::int64_t hi = 0;
  (void)group(lo, hi);
  const std::int64_t phase = hi + read_delay(lo, hi);
  std::int64_t t = next_at_phase(ns(due) - period_ + 1, phase);
  if (t < ns(now) + period_ / 2) t += period_;
  return at_ns(t);
}

std::int64_t StepPhase::read_after_step_us() const noexcept {
  std::int64_t lo = 0;
  std::int64_t hi = 0;
  if (!known() || !group(lo, hi)) return 0;
  return read_delay(lo, hi) / 1000;
}

std::int64_t StepPhase::spread_us() const noexcept {
  std::int64_t lo = 0;
  std::int64_t hi = 0;
  if (!known() || !group(lo, hi)) return 0;
  return (hi - lo) / 1000;
}

}  // namespace hbeam::daemon
