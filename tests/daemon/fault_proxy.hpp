#pragma once
/// @file A fault-injecting TCP proxy for the reliability tests: it sits between hbeamd and a station and,
/// on command, delays, drops, duplicates, reorders, corrupts, stalls or cuts what passes, or refuses new
/// connections. It runs on its own io_context thread, like a flaky cable or switch between machines.

#include "hbeam/station/detail/asio.hpp"  // first: see there

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <thread>
#include <vector>

namespace hbeam::daemon::test {

/// One direction of the proxied link.
enum class Direction : std::size_t {
  kToTarget = 0,  ///< client (hbeamd) to target (station): requests
  kToClient = 1,  ///< target to client: replies and telemetry
};

/// A TCP proxy on 127.0.0.1:0 forwarding every accepted connection to one target endpoint.
///
/// - Every command is thread-safe and takes effect for the next chunk (a chunk is what one read got).
/// - Faults apply to every connection, current and future, until pass() clears them.
/// - Bounded: at most kMaxConnections at once, at most kMaxQueuedBytes waiting per direction (reading
///   stops until it drains, so a stalled or delayed peer gets TCP backpressure, not memory growth).
/// - Frames that were written on (after the faults) are decoded with the hbeam frame codec and
///   counted by function code, so tests can prove what reached the other side; each is also logged
///   with its times (take_frame_log).
/// - The destructor closes everything and joins the thread; nothing outlives it.
class FaultProxy {
 public:
  /// Connections served at once; further ones are closed at accept.
  static constexpr std::size_t kMaxConnections = 16;
  /// Bytes waiting to be written per direction before reading from that side pauses.
  static constexpr std::size_t kMaxQueuedBytes = 1 << 20;

  /// Counters of one direction since construction (all connections).
  struct Counters {
    std::uint64_t bytes_in = 0;           ///< bytes read from the source side
    std::uint64_t chunks_in = 0;          ///< chunks read from the source side
    std::uint64_t bytes_out = 0;          ///< bytes written to the other side
    std::uint64_t chunks_out = 0;         ///< chunks written to the other side
    std::uint64_t bytes_dropped = 0;      ///< bytes discarded by drop()
    std::uint64_t chunks_duplicated = 0;  ///< chunks sent twice by duplicate()
    std::uint64_t bytes_corrupted = 0;    ///< bytes flipped by corrupt()
    std::uint64_t chunks_delayed = 0;     ///< chunks held back by delay()
    std::uint64_t chunks_held = 0;        ///< chunks reorder() held back for a partner
    std::uint64_t chunks_reordered = 0;   ///< held chunks sent after the chunk that followed them
    std::uint64_t frames_out = 0;         ///< valid frames among the bytes written
    std::uint64_t frame_errors_out = 0;   ///< framing errors among the bytes written (corruption)
  };

  /// One valid frame written on, as the frame log keeps it.
  struct FrameRecord {
    std::chrono::steady_clock::time_point read_at;     ///< when the proxy read the chunk that ended it (its sender's time)
    std::chrono::steady_clock::time_point written_at;  ///< when it was written to the other side
    std::uint8_t function = 0;                         ///< its function code
    std::uint64_t connection = 0;                      ///< the proxied connection, 1, 2, ... in accept order
  };
  /// Frames the log holds per direction until take_frame_log(); beyond it new ones are dropped (counted).
  static constexpr std::size_t kMaxFrameLog = std::size_t{1} << 18;

  /// Listens on 127.0.0.1:0 and starts its thread; connections go to target.
  explicit FaultProxy(boost::asio::ip::tcp::endpoint target);
  /// Closes every connection and the listener, and joins the thread.
  ~FaultProxy();
  FaultProxy(const FaultProxy&) = delete;
  FaultProxy& operator=(const FaultProxy&) = delete;

  /// The port to connect to instead of the target.
  [[nodiscard]] std::uint16_t port() const noexcept { return port_; }

  /// Clears every fault (delay, drop, duplicate, reorder, corrupt, stall, refuse, an armed cut); queued
  /// and held bytes flow.
  void pass();
  /// Holds each chunk of direction d for ms before writing it (order kept); 0 clears.
  void delay(Direction d, std::chrono::milliseconds ms);
  /// Discards every chunk of direction d (on) or stops discarding (off).
  void drop(Direction d, bool on = true);
  /// Writes every chunk of direction d twice (on) or once (off).
  void duplicate(Direction d, bool on = true);
  /// How long reorder() holds a chunk waiting for the one to swap it with, by default.
  static constexpr std::chrono::milliseconds kReorderWindow{20};
  /// Swaps the next n pairs of chunks of direction d: a chunk is held until the next one has been
  /// sent, or for `window` when none follows (then it goes alone, late).
  void reorder(Direction d, std::size_t n, std::chrono::milliseconds window = kReorderWindow);
  /// Flips one byte (the middle one) of each of the next n chunks of direction d.
  void corrupt(Direction d, std::size_t n);
  /// Stops forwarding both ways (on) while keeping the connections open; off lets the held bytes go.
  void stall(bool on = true);
  /// Closes both sides of every current connection now.
  void cut();
  /// Closes every new connection at once (on) or accepts again (off).
  void refuse(bool on = true);
  /// Cuts every connection right after a frame with this function code was written in direction d
  /// (once; pass() disarms it).
  void cut_after_frame(Direction d, std::uint8_t function);

  /// The counters of direction d.
  [[nodiscard]] Counters counters(Direction d) const;
  /// Valid frames with this function code written in direction d.
  [[nodiscard]] std::uint64_t frames(Direction d, std::uint8_t function) const;
  /// Moves out the frames written in direction d since the last call, oldest first (an independent
  /// record of what reached the other side, with the time the sender's bytes arrived).
  [[nodiscard]] std::vector<FrameRecord> take_frame_log(Direction d);
  /// Frames the log of direction d could not keep (it held kMaxFrameLog).
  [[nodiscard]] std::uint64_t frame_log_dropped(Direction d) const;
  /// Connections accepted and forwarded.
  [[nodiscard]] std::uint64_t accepted() const noexcept;
  /// Connections closed at accept (refuse(), or kMaxConnections reached, or the target unreachable).
  [[nodiscard]] std::uint64_t refused() const noexcept;
  /// Connections closed by cut() or cut_after_frame().
  [[nodiscard]] std::uint64_t cuts() const noexcept;
  /// Connections open now.
  [[nodiscard]] std::size_t open() const noexcept;

  struct Core;  ///< implementation, shared with pending handlers

 private:
  std::unique_ptr<boost::asio::io_context> io_;  // outlives core_ and the thread
  std::shared_ptr<Core> core_;
  std::thread thread_;
  std::uint16_t port_ = 0;
};

}  // namespace hbeam::daemon::test
