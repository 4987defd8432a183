#pragma once
/// @file What the status, twin and web servers share against a hostile or careless client, written
/// once: an accept loop that backs off when descriptors run out, the choice of lane for a new
/// connection (a normal slot, or the small reserve lane that still serves a stop when every slot is
/// taken), the reserve pool itself, and the repair of a stop's reason.

#include "hbeam/station/detail/asio.hpp"  // first: see there

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <list>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>

namespace hbeam::daemon {

/// async_accept in a loop on one acceptor. When accept fails because descriptors or buffers ran out
/// (EMFILE, ENFILE, ENOBUFS, ENOMEM) it waits a back-off period before trying again instead of
/// spinning; any other error is retried at once (the failed connection is gone).
class AcceptLoop {
 public:
  /// Receives every accepted socket.
  using Handler = std::function<void(boost::asio::ip::tcp::socket)>;

  /// Binds and listens on endpoint (throws boost::system::system_error, e.g. port in use).
  AcceptLoop(boost::asio::io_context& io, const boost::asio::ip::tcp::endpoint& endpoint,
             std::chrono::milliseconds backoff = std::chrono::milliseconds(100));
  ~AcceptLoop();
  AcceptLoop(const AcceptLoop&) = delete;
  AcceptLoop& operator=(const AcceptLoop&) = delete;

  /// Starts accepting; handler runs on the io_context's thread for every connection.
  void start(Handler handler);
  /// Stops accepting and closes the acceptor (pending completions are dropped).
  void stop();
  /// The bound endpoint (the real port when bound to 0).
  [[nodiscard]] boost::asio::ip::tcp::endpoint local_endpoint() const;
  /// Times accept backed off since start (descriptors or buffers exhausted).
  [[nodiscard]] std::uint64_t backoffs() const noexcept;

  struct State;  ///< implementation, shared with pending operations

 private:
  std::shared_ptr<State> state_;
};

/// True for the accept errors that mean "out of descriptors or kernel memory": retrying at once spins.
[[nodiscard]] bool is_resource_exhaustion(const boost::system::error_code& ec) noexcept;

/// Where a new connection goes.
enum class Lane {
  kNormal,   ///< a normal slot
  kReserve,  ///< the reserve lane: one line (or request) within a short deadline, only stops served
};

/// Limits of one server's connections.
struct ConnectionLimits {
  std::size_t max_clients = 64;     ///< normal slots
  std::size_t max_per_peer = 16;    ///< normal slots one non-loopback address may hold (0: no limit)
  std::size_t reserve = 8;          ///< reserve lane connections at once (the oldest is closed for a new one)
};

/// True for a loopback address, IPv4-mapped ones ("::ffff:127.0.0.1" on a dual-stack bind) included.
[[nodiscard]] bool is_loopback_peer(const boost::asio::ip::address& a) noexcept;

/// The lane for a connection from peer when `open` normal slots are taken, `open_from_peer` of them
/// by peer's address. Loopback peers are not limited per address: every local user shares 127.0.0.1,
/// so a per-address cap would let one local user lock out the others; the reserve lane is what keeps
/// the stop reachable for them.
[[nodiscard]] Lane choose_lane(const ConnectionLimits& limits, std::size_t open, std::size_t open_from_peer,
                               const boost::asio::ip::address& peer) noexcept;

/// Counts open connections per address (for ConnectionLimits::max_per_peer).
class PeerCounts {
 public:
  /// One more connection from a.
  void add(const boost::asio::ip::address& a) { ++counts_[a]; }
  /// One fewer connection from a.
  void remove(const boost::asio::ip::address& a);
  /// Connections from a.
  [[nodiscard]] std::size_t count(const boost::asio::ip::address& a) const;

 private:
  std::map<boost::asio::ip::address, std::size_t> counts_;
};

/// The reserve lane's connections: at most `capacity`; adding one more closes the oldest, so a flood
/// of connections cannot keep the lane full longer than it takes a stop line to arrive.
class ReservePool {
 public:
  /// Closes one connection (it must then call remove() with its id, possibly from inside close).
  using Closer = std::function<void()>;

  /// A pool of at most capacity connections (at least 1).
  explicit ReservePool(std::size_t capacity) noexcept : capacity_(capacity == 0 ? 1 : capacity) {}

  /// Adds a connection, closing the oldest first when full; returns its id.
  std::uint64_t add(Closer close);
  /// Forgets a connection (closed by itself); unknown ids are ignored.
  void remove(std::uint64_t id);
  /// Closes every connection.
  void close_all();
  /// Connections in the pool now.
  [[nodiscard]] std::size_t size() const noexcept { return entries_.size(); }
  /// Connections closed to make room for newer ones since start.
  [[nodiscard]] std::uint64_t evicted() const noexcept { return evicted_; }

 private:
  std::size_t capacity_;
  std::uint64_t next_id_ = 0;
  std::uint64_t evicted_ = 0;
  std::list<std::pair<std::uint64_t, Closer>> entries_;  // oldest first
};

/// Longest stop reason kept, in bytes (the rest is cut): it goes into the log and the fault record.
inline constexpr std::size_t kMaxStopReason = 200;

/// A stop's reason made safe to log and record, and what was wrong with the one given.
struct StopReason {
  std::string text;     ///< the reason to use
  std::string problem;  ///< empty when the given reason was used as is; else what was replaced and why
};

/// The reason of a stop request (reason: the request's "reason" value, nullptr when missing). Never
/// refuses: missing or empty gives "(no reason given)", a non-string "(invalid reason: <type>)", a long
/// one is cut at kMaxStopReason bytes (on a character boundary) and control characters become spaces.
[[nodiscard]] StopReason sanitize_stop_reason(const nlohmann::json* reason);

/// s with every byte that is not part of valid UTF-8 replaced by '?': a request whose reason holds a
/// stray byte still parses (such bytes are legal JSON nowhere else, so its structure is unchanged).
[[nodiscard]] std::string repair_utf8(std::string_view s);

/// True when s is valid UTF-8.
[[nodiscard]] bool is_valid_utf8(std::string_view s) noexcept;

}  // namespace hbeam::daemon
