#include "hbeam/daemon/station_clock.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace hbeam::daemon {

StationClock::StationClock(double dt_s) : step_us_(dt_s * 1e6) {
  if (!(step_us_ > 0.0) || !std::isfinite(step_us_)) throw std::invalid_argument("StationClock: dt must be positive");
}

int StationClock::since_base(const StationTimes& times) const noexcept {
  // The fastest station counts; a slower one shows as trailing the plan.
  int steps = 0;
  for (std::size_t i = 0; i < times.size(); ++i) {
    const double d = static_cast<double>(times[i]) - static_cast<double>(base_[i]);
    steps = std::max(steps, static_cast<int>(std::llround(d / step_us_)));
  }
  return steps;
}

int StationClock::step_tick(const StationTimes& times, int job_step, int plan_step) noexcept {
  if (!stepped_) {
    base_job_step_ = counts_ ? base_job_step_ + since_base(times) : job_step;
    base_ = times;
    base_plan_step_ = plan_step;
    counts_ = true;
  }
  stepped_ = true;
  return since_base(times);
}

std::optional<int> StationClock::job_step_now(const StationTimes& times) const noexcept {
  if (!counts_) return std::nullopt;
  return base_job_step_ + since_base(times) + 1;
}

}  // namespace hbeam::daemon
