#pragma once
// The network face of one emulated station: an Asio TCP server on a caller-provided io_context.

#include <atomic>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>

#include "hbeam/station/detail/asio.hpp"  // first: see there
#include "hbeam/station/station_config.hpp"
#include "hbeam/station/station_model.hpp"

namespace hbeam::station {

/// Serves one StationModel over TCP, one master at a time.
///
/// - Steps the model every step_dt / time_scale of wall time (catching up at most a few steps if late).
/// - One master at a time: while a session is open, further connections are accepted and closed at
///   once (refused), so a second master learns immediately that the station is taken.
/// - Every valid frame feeds the model's watchdog; requests are answered by a RequestDispatcher;
///   telemetry is streamed at the subscribed rate (in station time, i.e. rate * time_scale frames per
///   wall second); telemetry that does not fit the outbound buffer of a slow master is dropped.
/// - Deadlines: a master silent for read_timeout, or a write not done within write_timeout, is dropped.
/// - Garbage: the decoder resynchronises on the next magic; a master that sends
///   max_consecutive_decode_errors framing errors with no valid frame in between is dropped.
/// - eof, connection reset and operation_aborted are normal closes (logged at debug level).
///
/// Threading: all work runs on a strand of the io_context, so it may be run by one or more threads.
/// stop() may be called from any thread. Destroy the server from the io_context's thread or when the
/// io_context is not running; pending handlers then complete harmlessly.
class StationServer {
 public:
  /// Network options (wall-clock times).
  struct Options {
    boost::asio::ip::tcp::endpoint endpoint{boost::asio::ip::make_address_v4("127.0.0.1"),
                                            0};     ///< port 0: ephemeral
    std::chrono::milliseconds read_timeout{5000};   ///< drop a master silent this long
    std::chrono::milliseconds write_timeout{2000};  ///< drop a master that does not take a write this long
    std::size_t max_consecutive_decode_errors = 8;  ///< drop a master after this many framing errors in a row
  };

  /// Validates config (std::invalid_argument) and binds and listens on options.endpoint
  /// (boost::system::system_error, e.g. port in use). Nothing runs until start().
  StationServer(boost::asio::io_context& io, StationConfig config, Options options);
  /// Binds with default Options on endpoint.
  StationServer(boost::asio::io_context& io, StationConfig config, boost::asio::ip::tcp::endpoint endpoint);
  /// Closes everything (see the class comment for when to call it).
  ~StationServer();
  StationServer(const StationServer&) = delete;
  StationServer& operator=(const StationServer&) = delete;

  /// Starts accepting masters and stepping the model.
  void start();
  /// Stops accepting, closes the session and stops stepping; safe from any thread; idempotent.
  void stop();

  /// The bound endpoint (with the real port when bound to port 0).
  [[nodiscard]] boost::asio::ip::tcp::endpoint local_endpoint() const;
  /// The model; touch it only from a handler running on the server's io_context (or when it is idle).
  [[nodiscard]] StationModel& model() noexcept;
  /// Short name for logs, e.g. "G" or "W3".
  [[nodiscard]] const std::string& name() const noexcept;

  /// Masters served (sessions opened) so far; readable from any thread.
  [[nodiscard]] std::uint64_t sessions_served() const noexcept;
  /// Connections refused because a master was already connected; readable from any thread.
  [[nodiscard]] std::uint64_t sessions_refused() const noexcept;
  /// Sessions closed so far; readable from any thread.
  [[nodiscard]] std::uint64_t sessions_closed() const noexcept;
  /// Framing errors seen so far over all sessions; readable from any thread.
  [[nodiscard]] std::uint64_t decode_errors() const noexcept;

  struct Core;  ///< implementation, shared with pending handlers

 private:
  std::shared_ptr<Core> core_;
};

/// Short name of a station for logs: "G" for the gripper (with its id if not 0), "W<id>" for a welder.
[[nodiscard]] std::string station_name(const StationConfig& config);

}  // namespace hbeam::station
