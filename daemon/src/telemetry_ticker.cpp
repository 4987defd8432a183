#include "hbeam/daemon/telemetry_ticker.hpp"

#include <spdlog/spdlog.h>

#include <exception>
#include <stdexcept>

namespace hbeam::daemon {

namespace asio = boost::asio;
using Clock = std::chrono::steady_clock;

struct TelemetryTicker::State : std::enable_shared_from_this<TelemetryTicker::State> {
  State(asio::io_context& io, std::chrono::nanoseconds p, Tick t)
      : timer(io), period(p), tick(std::move(t)) {}
  void schedule();
  asio::steady_timer timer;
  std::chrono::nanoseconds period;
  Tick tick;
  Clock::time_point next{};
  bool started = false;
  bool stopped = false;
};

void TelemetryTicker::State::schedule() {
  if (stopped) return;
  next += period;
  const auto now = Clock::now();
  if (next < now) next = now;  // late: tick at once, do not catch up
  timer.expires_at(next);
  timer.async_wait([self = shared_from_this()](const boost::system::error_code& ec) {
    if (ec || self->stopped) return;
    try {
      if (self->tick) self->tick();
    } catch (const std::exception& e) {
      spdlog::error("telemetry: {}", e.what());
    }
    self->schedule();
  });
}

TelemetryTicker::TelemetryTicker(asio::io_context& io, std::chrono::nanoseconds period, Tick tick)
    : state_(std::make_shared<State>(io, period, std::move(tick))) {
  if (period <= std::chrono::nanoseconds::zero())
    throw std::invalid_argument("TelemetryTicker: the period must be positive");
}

TelemetryTicker::~TelemetryTicker() {
  stop();
}

void TelemetryTicker::start() {
  if (state_->started || state_->stopped) return;
  state_->started = true;
  state_->next = Clock::now();
  state_->schedule();
}

void TelemetryTicker::stop() {
  if (state_->stopped) return;
  state_->stopped = true;
  state_->tick = nullptr;  // what it refers to may go before the pending wait completes
  state_->timer.cancel();
}

std::chrono::nanoseconds TelemetryTicker::period() const noexcept {
  return state_->period;
}

}  // namespace hbeam::daemon
