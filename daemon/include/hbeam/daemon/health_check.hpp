#pragma once
/// @file The daemon's health for /healthz, judged from Cell::metrics(): healthy when every station link
/// is up and the control loop is stepping. Header-only: a few lines on the io_context's thread.

#include <chrono>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>

namespace hbeam::daemon {

/// Remembers when the loop last stepped; not thread-safe (the io_context's thread calls it).
class HealthCheck {
 public:
  using Clock = std::chrono::steady_clock;

  /// The loop is stalled when its step count has not moved for stall_after (wall time; use a few
  /// control periods, at least a second).
  explicit HealthCheck(std::chrono::milliseconds stall_after) : stall_after_(stall_after) {}

  /// nullopt when healthy, else why not. Reads "links" [{name, up}] and "loop_steps" of cell_metrics.
  [[nodiscard]] std::optional<std::string> operator()(const nlohmann::json& cell_metrics,
                                                      Clock::time_point now = Clock::now()) {
    if (!cell_metrics.is_object()) return std::string("no cell metrics");
    std::string down;
    if (const auto it = cell_metrics.find("links"); it != cell_metrics.end() && it->is_array()) {
      for (const auto& l : *it) {
        if (!l.is_object() || l.value("up", false)) continue;
        if (!down.empty()) down += ", ";
        down += l.value("name", std::string("?"));
      }
    } else {
      return std::string("no station links reported");
    }
    const auto steps_it = cell_metrics.find("loop_steps");
    const std::uint64_t steps =
        steps_it != cell_metrics.end() && steps_it->is_number_integer() ? steps_it->get<std::uint64_t>() : 0;
    if (!seen_ || steps != last_steps_) {
      seen_ = true;
      last_steps_ = steps;
      last_change_ = now;
    }
    if (!down.empty()) {
      last_change_ = now;  // the loop waits for every link: its stall clock starts when they are all up
      return "station link down: " + down;
    }
    if (now - last_change_ > stall_after_) {
      const auto ms = std::chrono::duration_cast<std::chrono::milliseconds>(now - last_change_).count();
      return "control loop stalled: no step for " + std::to_string(ms) + " ms";
    }
    return std::nullopt;
  }

 private:
  std::chrono::milliseconds stall_after_;
  bool seen_ = false;
  std::uint64_t last_steps_ = 0;
  Clock::time_point last_change_{};
};

}  // namespace hbeam::daemon
