#pragma once
/// @file The slow-client rule of the twin and web streams, in one place: a client's unsent messages
/// are at most max_events events (the oldest dropped first) and only the newest telemetry, so memory
/// stays bounded whatever the client does and the control loop never waits for it.

#include <cstddef>
#include <deque>
#include <memory>
#include <string>

namespace hbeam::daemon {

/// One client's outgoing messages. Messages are shared, serialised once for every client.
class OutboundQueue {
 public:
  /// A serialised message.
  using Message = std::shared_ptr<const std::string>;

  /// A queue keeping at most max_events events.
  explicit OutboundQueue(std::size_t max_events) noexcept : max_events_(max_events) {}

  /// Queues an event in order; returns true when the oldest was dropped to make room.
  bool push_event(Message m) {
    const bool dropped = events_.size() >= max_events_;
    if (dropped) events_.pop_front();
    events_.push_back(std::move(m));
    return dropped;
  }
  /// Makes m the waiting telemetry; returns true when it replaced (dropped) an unsent one.
  bool push_telemetry(Message m) {
    const bool dropped = telemetry_ != nullptr;
    telemetry_ = std::move(m);
    return dropped;
  }
  /// The oldest waiting event, taken out; null when there is none.
  [[nodiscard]] Message pop_event() {
    if (events_.empty()) return nullptr;
    Message m = std::move(events_.front());
    events_.pop_front();
    return m;
  }
  /// The waiting telemetry, taken out; null when there is none.
  [[nodiscard]] Message take_telemetry() noexcept { return std::move(telemetry_); }
  /// Events waiting.
  [[nodiscard]] std::size_t events() const noexcept { return events_.size(); }
  /// Messages waiting (events and telemetry).
  [[nodiscard]] std::size_t size() const noexcept { return events_.size() + (telemetry_ ? 1U : 0U); }
  /// True when nothing waits.
  [[nodiscard]] bool empty() const noexcept { return size() == 0; }
  /// Drops everything (the client closed).
  void clear() noexcept {
    events_.clear();
    telemetry_.reset();
  }

 private:
  std::size_t max_events_;
  std::deque<Message> events_;
  Message telemetry_;
};

}  // namespace hbeam::daemon
