#pragma once
/// @file The core under the status, twin and web servers, in the manner of Asio's HTTP server example
/// (server, connection_manager, connection): the acceptor with its back-off, the lane of each new
/// connection and the per-peer cap (server_guard.hpp), the open connections and the reserve lane's,
/// a connection's deadlines, the line deadline of the JSON-lines servers, and which errors are a
/// normal close. Each server keeps only its sessions' own protocol.

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "hbeam/daemon/line_framer.hpp"
#include "hbeam/daemon/server_guard.hpp"
#include "hbeam/station/detail/asio.hpp"  // first: see there

namespace hbeam::daemon {

/// True for the errors that end a connection in the ordinary way: end of stream, our own close
/// (operation_aborted), a reset or a broken pipe. They are not worth a log line.
[[nodiscard]] bool is_normal_close(const boost::system::error_code& ec) noexcept;

/// The error text for a framed line that is not a line (too long, or holding a NUL byte); empty for
/// LineFramer::Result::kLine and kNeedMore.
[[nodiscard]] std::string line_refusal(LineFramer::Result result, const LineFramer& framer);

/// Limits and socket options of a StreamServer's connections.
struct StreamOptions {
  ConnectionLimits limits;    ///< normal slots, the per-peer cap, the reserve lane
  bool no_delay = false;      ///< TCP_NODELAY: a stream of small messages is not held back
  int send_buffer_bytes = 0;  ///< SO_SNDBUF: bounds kernel memory per connection too; 0 = the system's
};

/// The accept side and the bookkeeping of one server, on a caller's io_context (single-threaded use).
/// Session is the server's connection type: it has close(), which must call forget() with its lane
/// and id. Normal connections are held until removed; reserve lane ones sit in a ReservePool, where
/// a new one closes the oldest when the lane is full.
template <class Session>
class StreamServer {
 public:
  /// Makes the session for an accepted socket on its lane and add()s it.
  using Admit = std::function<void(boost::asio::ip::tcp::socket socket, Lane lane)>;

  /// Binds and listens on endpoint (throws boost::system::system_error, e.g. port in use).
  StreamServer(boost::asio::io_context& io, const boost::asio::ip::tcp::endpoint& endpoint,
               StreamOptions options)
      : acceptor_(io, endpoint), options_(options), reserve_(options.limits.reserve) {}

  /// Starts accepting; admit runs on the io_context's thread for every connection still open.
  void start(Admit admit) {
    acceptor_.start([this, admit = std::move(admit)](boost::asio::ip::tcp::socket socket) {
      boost::system::error_code ec;
      const auto peer = socket.remote_endpoint(ec);
      if (ec || stopped_) return;  // already gone
      const Lane lane =
          choose_lane(options_.limits, open_.size(), peers_.count(peer.address()), peer.address());
      boost::system::error_code ignored;
      if (options_.no_delay) socket.set_option(boost::asio::ip::tcp::no_delay(true), ignored);
      if (options_.send_buffer_bytes > 0)
        socket.set_option(boost::asio::socket_base::send_buffer_size(options_.send_buffer_bytes), ignored);
      admit(std::move(socket), lane);
    });
  }

  /// Stops accepting and closes every connection, both lanes.
  void stop() {
    if (stopped_) return;
    stopped_ = true;
    acceptor_.stop();
    for (const auto& s : sessions()) s->close();
    open_.clear();
    reserve_.close_all();
  }

  /// Holds session, from address, on lane until forget(); returns its id.
  std::uint64_t add(Lane lane, const std::shared_ptr<Session>& session,
                    const boost::asio::ip::address& address) {
    if (lane == Lane::kReserve) return reserve_.add([session] { session->close(); });
    const std::uint64_t id = ++next_id_;
    open_.emplace(id, Entry{session, address});
    peers_.add(address);
    return id;
  }
  /// Forgets connection id of lane, closed (served: a reserve lane connection got its one request
  /// answered); unknown ids are ignored. The caller keeps its session alive through the call
  /// (shared_from_this): this may drop the last reference.
  void forget(Lane lane, std::uint64_t id, bool served = false) {
    if (lane == Lane::kReserve) {
      if (!served) ++reserve_refused_;
      return reserve_.remove(id);
    }
    const auto it = open_.find(id);
    if (it == open_.end()) return;
    peers_.remove(it->second.address);
    open_.erase(it);
  }
  /// Hands normal connection id to another session (an HTTP connection upgraded to a WebSocket).
  void replace(std::uint64_t id, const std::shared_ptr<Session>& session) {
    if (const auto it = open_.find(id); it != open_.end()) it->second.session = session;
  }

  /// The normal connections now, oldest first: a copy, so a close while iterating is harmless.
  [[nodiscard]] std::vector<std::shared_ptr<Session>> sessions() const {
    std::vector<std::shared_ptr<Session>> out;
    out.reserve(open_.size());
    for (const auto& [id, e] : open_) out.push_back(e.session);
    return out;
  }
  /// Normal connections open now.
  [[nodiscard]] std::size_t size() const noexcept { return open_.size(); }
  /// True when no normal connection is open.
  [[nodiscard]] bool empty() const noexcept { return open_.empty(); }
  /// Reserve lane connections open now.
  [[nodiscard]] std::size_t reserve_size() const noexcept { return reserve_.size(); }
  /// Reserve lane connections closed for a newer one since start.
  [[nodiscard]] std::uint64_t reserve_evicted() const noexcept { return reserve_.evicted(); }
  /// Reserve lane connections closed without their request served since start.
  [[nodiscard]] std::uint64_t reserve_refused() const noexcept { return reserve_refused_; }
  /// Times accept backed off for want of descriptors since start.
  [[nodiscard]] std::uint64_t accept_backoffs() const noexcept { return acceptor_.backoffs(); }
  /// The bound endpoint (the real port when bound to 0).
  [[nodiscard]] boost::asio::ip::tcp::endpoint local_endpoint() const { return acceptor_.local_endpoint(); }
  /// True after stop().
  [[nodiscard]] bool stopped() const noexcept { return stopped_; }
  /// The limits and options in use.
  [[nodiscard]] const StreamOptions& options() const noexcept { return options_; }

 private:
  struct Entry {
    std::shared_ptr<Session> session;
    boost::asio::ip::address address;
  };
  AcceptLoop acceptor_;
  StreamOptions options_;
  std::map<std::uint64_t, Entry> open_;  // by id: accept order
  PeerCounts peers_;
  ReservePool reserve_;
  std::uint64_t next_id_ = 0;
  std::uint64_t reserve_refused_ = 0;
  bool stopped_ = false;
};

/// One deadline of a connection: a timer that calls back on expiry unless cancelled or armed again
/// first. An expiry already queued when it was re-armed or cancelled is dropped.
class Deadline {
 public:
  /// A deadline not armed, on ex.
  explicit Deadline(const boost::asio::any_io_executor& ex) : timer_(ex) {}

  /// (Re)starts the deadline: on_expiry() runs after `after`. on_expiry must hold the deadline's
  /// owner alive (capture its shared_ptr): the wait refers to this object.
  template <class F>
  void arm(std::chrono::steady_clock::duration after, F on_expiry) {
    const std::uint64_t generation = ++generation_;
    armed_ = true;
    timer_.expires_after(after);
    timer_.async_wait(
        [this, generation, f = std::move(on_expiry)](const boost::system::error_code& ec) mutable {
          if (ec || generation != generation_) return;
          armed_ = false;
          f();
        });
  }
  /// Stops the deadline (nothing runs).
  void cancel() {
    ++generation_;
    armed_ = false;
    timer_.cancel();
  }
  /// True between arm() and its expiry or cancel().
  [[nodiscard]] bool armed() const noexcept { return armed_; }

 private:
  boost::asio::steady_timer timer_;
  std::uint64_t generation_ = 0;
  bool armed_ = false;
};

/// The read side of a JSON-lines connection (the status and twin streams): frames the bytes read
/// into lines, refuses what is not a line, and runs the line deadline from a line's first byte to its
/// end, so bytes trickling in cannot extend it.
class LineReader {
 public:
  /// A reader of lines of at most max_line bytes, its deadline on ex.
  LineReader(const boost::asio::any_io_executor& ex, std::size_t max_line)
      : framer_(max_line), deadline_(ex) {}

  /// Frames data while more() holds: on_line(line) for each non-empty line, on_refused(error) for a
  /// line too long or holding a NUL byte. What is left when more() turns false is dropped.
  template <class More, class OnLine, class OnRefused>
  void consume(std::string_view data, More more, OnLine on_line, OnRefused on_refused) {
    while (more()) {
      const LineFramer::Result r = framer_.next(data);
      if (r == LineFramer::Result::kNeedMore) break;
      ++lines_;
      if (r != LineFramer::Result::kLine)
        on_refused(line_refusal(r, framer_));
      else if (!framer_.line().empty())  // an empty line is no request: no deadline restarts for it
        on_line(framer_.line());
    }
  }

  /// Call after consume(): a line begun and not ended starts its deadline, once; no partial line
  /// cancels it. on_expiry must hold the reader's owner alive (see Deadline::arm).
  template <class F>
  void update_deadline(std::chrono::steady_clock::duration timeout, F on_expiry) {
    if (!framer_.mid_line()) {
      if (deadline_.armed()) deadline_.cancel();
      return;
    }
    if (deadline_.armed() && deadline_line_ == lines_) return;  // the same line: its deadline runs on
    deadline_line_ = lines_;
    deadline_.arm(timeout, std::move(on_expiry));
  }
  /// Stops the line deadline.
  void cancel_deadline() { deadline_.cancel(); }

 private:
  LineFramer framer_;
  Deadline deadline_;
  std::uint64_t lines_ = 0;          // lines ended so far
  std::uint64_t deadline_line_ = 0;  // lines ended before the one the deadline runs for
};

/// Shuts a socket down both ways and closes it, errors ignored (the peer may be gone already).
void close_socket(boost::asio::ip::tcp::socket& socket) noexcept;

/// The error text of a line not finished within timeout of its first byte.
[[nodiscard]] std::string line_timeout_refusal(std::chrono::milliseconds timeout);

}  // namespace hbeam::daemon
