#pragma once
/// @file The last N durations of one phase of the control loop, in microseconds, for the status and
/// metrics quantiles (the Prometheus histograms hold every observation; this holds the recent ones).

#include <cstddef>
#include <cstdint>
#include <vector>

namespace hbeam::daemon {

/// A fixed-capacity ring of durations. Recording never allocates after construction.
class LatencyRing {
 public:
  /// Quantiles of what the ring holds (all zero when empty).
  struct Summary {
    std::size_t count = 0;  ///< durations held
    std::uint32_t p50_us = 0;  ///< median
    std::uint32_t p99_us = 0;  ///< 99th percentile
    std::uint32_t max_us = 0;  ///< largest
  };

  /// Holds the last capacity durations (capacity > 0).
  explicit LatencyRing(std::size_t capacity);
  /// Records one duration, replacing the oldest once full.
  void add(std::uint32_t us) noexcept;
  /// The quantiles of the durations held (sorts a copy: for status, not for the loop).
  [[nodiscard]] Summary summary() const;

 private:
  std::vector<std::uint32_t> values_;
  std::size_t capacity_;
  std::size_t next_ = 0;
};

}  // namespace hbeam::daemon
