#pragma once
/// @file The status and control server: JSON lines over TCP. One request object per line, one reply
/// object per line. Framing errors (oversized lines) are answered here; the requests themselves by
/// handle_control_request.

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

class Cell;

/// Answers one request line (without its newline) from peer ("address:port") with one reply object.
using LineHandler = std::function<nlohmann::json(std::string_view line, const std::string& peer)>;

/// A JSON-lines server on a caller's io_context (single-threaded use).
class StatusServer {
 public:
  /// Limits and deadlines (wall time).
  struct Options {
    std::size_t max_line = 65536;                    ///< longer lines get an error reply and are skipped
    std::size_t max_clients = 64;                    ///< further connections are closed at once
    std::size_t max_output = 1 << 20;                ///< a client with more unsent bytes is dropped
    std::chrono::milliseconds idle_timeout{300000};  ///< a client silent this long is dropped
    std::chrono::milliseconds write_timeout{2000};   ///< a write not done this long drops the client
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
  /// Clients connected now.
  [[nodiscard]] std::size_t clients() const noexcept;
  /// Requests answered so far.
  [[nodiscard]] std::uint64_t requests() const noexcept;

  struct Core;  ///< implementation, shared with sessions

 private:
  std::shared_ptr<Core> core_;
};

/// Answers one control request for cell: parses the JSON object, checks "cmd" and, for commands that
/// change the cell, "token"; never throws. Replies {"ok": true, ...result} or {"ok": false, "error": ...}.
/// Every command that changes the cell is logged with peer and its outcome (refusals too).
[[nodiscard]] nlohmann::json handle_control_request(Cell& cell, const std::string& token, std::string_view line,
                                                   const std::string& peer = "local");

}  // namespace hbeam::daemon
