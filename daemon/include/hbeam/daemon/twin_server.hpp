#pragma once
/// @file The digital-twin stream: JSON lines over TCP. Every client receives the telemetry the caller
/// publishes (the daemon's TelemetryTicker, at a fixed rate) and the cell's events; a client may send a collision-risk alert. A slow client never slows the
/// caller's io_context or grows memory: each has a bounded event queue and keeps only the newest
/// telemetry waiting; what does not fit is dropped and counted.

#include "hbeam/station/detail/asio.hpp"  // first: see there

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "hbeam/daemon/daemon_config.hpp"

namespace hbeam::daemon {

class Cell;

/// A JSON-lines fan-out server on a caller's io_context (single-threaded use: every callback and every
/// member function runs on that io_context's thread).
class TwinServer {
 public:
  /// Limits, rate and deadlines (wall time unless said otherwise).
  struct Options {
    /// Wall time between the caller's telemetry (its TelemetryTicker's period; reported in the metrics).
    std::chrono::nanoseconds telemetry_period{std::chrono::milliseconds(20)};
    std::size_t max_clients = 128;                    ///< normal slots; further connections get the reserve lane
    std::size_t max_clients_per_peer = 16;            ///< normal slots per non-loopback address (0: no limit)
    std::size_t reserve_clients = 8;                  ///< reserve lane connections (one alert line each)
    std::size_t max_line = 4096;                      ///< longer client lines get an error line and are skipped
    std::chrono::milliseconds line_timeout{5000};     ///< a client line not finished this long after its first byte
    std::chrono::milliseconds reserve_timeout{2000};  ///< a reserve lane connection's whole life
    /// Accept alerts from non-loopback peers (only possible on a non-loopback bind). Off: they are refused
    /// with an error naming the status port's estop, which anyone who reaches the cell may send.
    bool remote_alerts = false;
    std::size_t max_queued_events = 256;              ///< events (and replies) waiting per client; more are dropped
    std::chrono::milliseconds write_timeout{2000};    ///< a write not done this long closes the client
    int send_buffer_bytes = 65536;                    ///< SO_SNDBUF per client: bounds kernel memory too; 0 = default
  };

  /// Handles an alert from client `peer` with `reason` (already made safe); returns the reply object's extra fields.
  using AlertHandler = std::function<nlohmann::json(const std::string& peer, const std::string& reason)>;

  /// Counters since start.
  struct Counters {
    std::size_t clients = 0;               ///< connected now
    std::uint64_t accepted = 0;            ///< connections accepted
    std::uint64_t rejected = 0;            ///< connections given the reserve lane (max_clients) and not served
    std::uint64_t reserve_served = 0;      ///< alerts served on the reserve lane
    std::uint64_t line_timeouts = 0;       ///< clients closed by the line deadline
    std::uint64_t alerts_refused = 0;      ///< alerts refused (remote peer, remote_alerts off)
    std::uint64_t accept_backoffs = 0;     ///< accept paused for want of descriptors
    std::uint64_t closed_slow = 0;         ///< clients closed by the write deadline
    std::uint64_t telemetry_built = 0;     ///< telemetry messages built (seq of the newest)
    std::uint64_t telemetry_sent = 0;      ///< telemetry messages written, summed over clients
    std::uint64_t telemetry_dropped = 0;   ///< telemetry replaced before it was written, summed over clients
    std::uint64_t events_sent = 0;         ///< events and replies written, summed over clients
    std::uint64_t events_dropped = 0;      ///< events and replies dropped by full queues, summed over clients
    std::uint64_t alerts = 0;              ///< alerts accepted
    std::uint64_t errors = 0;              ///< malformed or oversized client lines
    std::size_t max_queued = 0;            ///< the most messages ever waiting for one client (bounded)
  };

  /// Binds and listens on endpoint (throws boost::system::system_error, e.g. port in use).
  TwinServer(boost::asio::io_context& io, const boost::asio::ip::tcp::endpoint& endpoint, Options options,
             AlertHandler alert);
  ~TwinServer();
  TwinServer(const TwinServer&) = delete;
  TwinServer& operator=(const TwinServer&) = delete;

  /// Starts accepting.
  void start();
  /// Stops accepting, closes every client.
  void stop();
  /// Sends a telemetry body (an object; "type":"telemetry" and "seq" are added) to every client, where
  /// it replaces any telemetry still unsent. With no client nothing is built.
  void publish_telemetry(nlohmann::json body);
  /// Sends an event (an object; "type":"event" is added) to every client.
  void publish_event(const nlohmann::json& event);
  /// The bound endpoint (real port when bound to 0).
  [[nodiscard]] boost::asio::ip::tcp::endpoint local_endpoint() const;
  /// Clients connected now (those telemetry goes to).
  [[nodiscard]] std::size_t clients() const noexcept;
  /// The counters now.
  [[nodiscard]] Counters counters() const;
  /// The counters and each client's own figures as JSON (for the metrics reply).
  [[nodiscard]] nlohmann::json metrics() const;

  struct Core;  ///< implementation, shared with sessions

 private:
  std::shared_ptr<Core> core_;
};

/// Telemetry wall period for a rate in cell Hz at a time scale: 1 / (hz * scale), never shorter than
/// 1 / kMaxTelemetryWallHz.
[[nodiscard]] std::chrono::nanoseconds telemetry_period(double hz, double time_scale) noexcept;

/// Highest telemetry rate in wall Hz, whatever the time scale: above any display's frame rate, and
/// beyond it writing to 100 clients takes a visible share of the control loop's thread (hbeam-bench fanout).
inline constexpr double kMaxTelemetryWallHz = 200.0;

/// Cell seconds since start: wall seconds times the time scale (the twin stream's "t").
[[nodiscard]] double cell_seconds(const DaemonConfig& config, std::chrono::steady_clock::time_point start);

/// A cell event as the twin stream sends it: the cell's wall-clock "t" becomes "unix_time" and "t" is
/// cell seconds since start, as in telemetry.
[[nodiscard]] nlohmann::json twin_event(const nlohmann::json& event, const DaemonConfig& config,
                                        std::chrono::steady_clock::time_point start);

/// The telemetry body of cell: "t" (cell seconds: wall seconds since `start` times the time scale),
/// "step" (control steps run), "mode", and each robot's name, y, six joints (rad), state and link.
[[nodiscard]] nlohmann::json cell_telemetry(const Cell& cell, const DaemonConfig& config,
                                            std::chrono::steady_clock::time_point start);

}  // namespace hbeam::daemon
