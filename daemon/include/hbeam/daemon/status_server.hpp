#pragma once
/// @file The status and control server: JSON lines over TCP. One request object per line, one reply
/// object per line, in order. Framing errors (oversized lines, NUL bytes, lines not finished in time)
/// are answered here; the requests themselves by the LineHandler (the daemon's: handle_control_line in
/// control_protocol.hpp). When every slot is taken a new connection still gets the reserve lane,
/// where one estop or status line is served.

#include "hbeam/station/detail/asio.hpp"  // first: see there

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>

namespace hbeam::daemon {

/// Sends the reply to one request line: call it once, now or later, on the server's io_context thread.
class Reply {
 public:
  /// Receives the reply as one line of JSON text (no newline).
  using Sink = std::function<void(std::string text)>;
  /// A reply going to sink.
  explicit Reply(Sink sink) : sink_(std::move(sink)) {}
  /// Sends reply, serialised here.
  void operator()(const nlohmann::json& reply) const;
  /// Sends a reply serialised elsewhere (a worker thread): one JSON object, no newline.
  void send_text(std::string text) const { sink_(std::move(text)); }

 private:
  Sink sink_;
};
/// Answers one request line (without its newline) from peer ("address:port") by calling reply once.
using LineHandler = std::function<void(std::string_view line, const std::string& peer, Reply reply)>;

/// A JSON-lines server on a caller's io_context (single-threaded use).
class StatusServer {
 public:
  /// Limits and deadlines (wall time).
  struct Options {
    std::size_t max_line = 65536;                    ///< longer lines get an error reply and are skipped
    std::size_t max_clients = 64;                    ///< normal slots; further connections get the reserve lane
    std::size_t max_clients_per_peer = 16;           ///< normal slots per non-loopback address (0: no limit)
    std::size_t reserve_clients = 8;                 ///< reserve lane connections at once (oldest closed first)
    std::size_t max_output = 1 << 20;                ///< a client with more unsent bytes is dropped
    std::chrono::milliseconds idle_timeout{300000};  ///< a client sending no request this long is dropped
    std::chrono::milliseconds line_timeout{5000};    ///< a line not finished this long after its first byte
    std::chrono::milliseconds reserve_timeout{2000};  ///< a reserve lane connection's whole life
    std::chrono::milliseconds write_timeout{2000};   ///< a write not done this long drops the client
  };

  /// Counters since start.
  struct Counters {
    std::size_t clients = 0;            ///< normal connections now
    std::size_t reserve_clients = 0;    ///< reserve lane connections now
    std::uint64_t requests = 0;         ///< request lines answered (both lanes)
    std::uint64_t reserve_served = 0;   ///< estop or status lines served on the reserve lane
    std::uint64_t reserve_refused = 0;  ///< reserve lane connections closed without service
    std::uint64_t reserve_evicted = 0;  ///< reserve lane connections closed for a newer one
    std::uint64_t line_timeouts = 0;    ///< connections closed by the line deadline
    std::uint64_t idle_timeouts = 0;    ///< connections closed by the idle deadline
    std::uint64_t accept_backoffs = 0;  ///< accept paused for want of descriptors
  };

  /// Binds and listens on endpoint (throws boost::system::system_error at start, e.g. port in use).
  StatusServer(boost::asio::io_context& io, const boost::asio::ip::tcp::endpoint& endpoint, Options options,
               LineHandler handler);
  ~StatusServer();
  StatusServer(const StatusServer&) = delete;
  StatusServer& operator=(const StatusServer&) = delete;

  /// Starts accepting.
  void start();
  /// Stops accepting and closes every client.
  void stop();
  /// The bound endpoint (real port when bound to 0).
  [[nodiscard]] boost::asio::ip::tcp::endpoint local_endpoint() const;
  /// Normal clients connected now.
  [[nodiscard]] std::size_t clients() const noexcept;
  /// Requests answered so far.
  [[nodiscard]] std::uint64_t requests() const noexcept;
  /// The counters now.
  [[nodiscard]] Counters counters() const;
  /// The counters as JSON (for the metrics reply).
  [[nodiscard]] nlohmann::json metrics() const;

  struct Core;  ///< implementation, shared with sessions

 private:
  std::shared_ptr<Core> core_;
};

}  // namespace hbeam::daemon
