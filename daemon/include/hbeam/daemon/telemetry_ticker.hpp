#pragma once
/// @file The telemetry clock: one timer on the caller's io_context that ticks once per period. The
/// daemon runs one and publishes each tick's sample of the robots to the twin and the web streams; a
/// WebServer used alone may run its own.

#include <chrono>
#include <functional>
#include <memory>

#include "hbeam/station/detail/asio.hpp"  // first: see there

namespace hbeam::daemon {

/// Calls its tick once per period, on the io_context's thread. A late tick runs at once and the ticks
/// missed are not caught up: telemetry is a sample, not a log.
class TelemetryTicker {
 public:
  /// One tick: builds and publishes a sample (an exception it throws is logged, the ticker goes on).
  using Tick = std::function<void()>;

  /// A stopped ticker; period must be positive (std::invalid_argument).
  TelemetryTicker(boost::asio::io_context& io, std::chrono::nanoseconds period, Tick tick);
  ~TelemetryTicker();
  TelemetryTicker(const TelemetryTicker&) = delete;
  TelemetryTicker& operator=(const TelemetryTicker&) = delete;

  /// Starts ticking: the first tick comes one period from now.
  void start();
  /// Stops for good (a pending tick is dropped).
  void stop();
  /// The wall time between ticks.
  [[nodiscard]] std::chrono::nanoseconds period() const noexcept;

  struct State;  ///< implementation, shared with the pending wait

 private:
  std::shared_ptr<State> state_;
};

}  // namespace hbeam::daemon
