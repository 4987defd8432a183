#pragma once
// Turns decoded request frames into calls on a StationModel and encodes the replies. Pure (no I/O),
// so the whole request/reply behaviour is testable without sockets; one instance per master session.

#include <cstddef>
#include <cstdint>
#include <span>

#include "hbeam/protocol/frame.hpp"
#include "hbeam/station/station_model.hpp"

namespace hbeam::station {

/// Answers one master's requests on behalf of a StationModel and numbers its telemetry.
class RequestDispatcher {
 public:
  /// Highest telemetry rate a master may subscribe to, Hz of station time.
  static constexpr std::uint16_t kMaxTelemetryHz = 100;

  /// Serves requests on model (which must outlive the dispatcher).
  explicit RequestDispatcher(StationModel& model) noexcept : model_(model) {}

  /// Handles one frame from the master: any frame feeds the watchdog; a request is answered with a
  /// response or an exception written to out (returns its size); other kinds get no reply (0).
  /// Requests addressed to neither this station's id nor kAnyStation get kWrongStation.
  [[nodiscard]] std::size_t handle(const protocol::Frame& frame, std::span<std::uint8_t> out) noexcept;

  /// Encodes the next telemetry event frame (sequence numbered from 0) into out; returns its size.
  [[nodiscard]] std::size_t encode_telemetry(std::span<std::uint8_t> out) noexcept;

  /// Subscribed telemetry rate, Hz of station time (0 = none).
  [[nodiscard]] std::uint16_t telemetry_rate_hz() const noexcept { return telemetry_rate_hz_; }
  /// Number of frames that were not requests and were ignored.
  [[nodiscard]] std::size_t ignored_frames() const noexcept { return ignored_; }

 private:
  template <class Request, class Fn>
  std::size_t serve(const protocol::Frame& frame, std::span<std::uint8_t> out, Fn&& fn) noexcept;

  StationModel& model_;
  std::uint16_t telemetry_rate_hz_ = 0;
  std::uint32_t telemetry_sequence_ = 0;
  std::size_t ignored_ = 0;
};

}  // namespace hbeam::station
