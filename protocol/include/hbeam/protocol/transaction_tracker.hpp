#pragma once
// Master-side bookkeeping of transaction ids: one request outstanding at a time, Modbus style.

#include <cstddef>
#include <cstdint>

#include "hbeam/protocol/frame.hpp"

namespace hbeam::protocol {

/// How a received frame relates to the master's outstanding request.
enum class ReplyMatch : std::uint8_t {
  kCurrent,   ///< the reply (or exception) to the outstanding request: use it
  kStale,     ///< a reply to an earlier, abandoned or completed request: drop it
  kUnknown,   ///< a reply with an id this master never issued recently, or the wrong function: drop it
  kNotReply,  ///< not a reply at all (an event or a request): route elsewhere
};

/// Issues transaction ids (1..65535, wrapping, never 0) and classifies replies, so that a late reply
/// to a timed-out request is never mistaken for the current one. Pure; no I/O, no allocation.
class TransactionTracker {
 public:
  /// How many of the most recent ids count as stale rather than unknown.
  static constexpr std::uint16_t kStaleWindow = 1024;

  /// Starts a transaction for function fn and returns its id; a still pending one is abandoned.
  [[nodiscard]] std::uint16_t begin(FunctionCode fn) noexcept;
  /// Classifies a received header; kCurrent completes the outstanding transaction.
  [[nodiscard]] ReplyMatch match(const FrameHeader& header) noexcept;
  /// Abandons the outstanding transaction (e.g. on timeout): its reply will be kStale.
  void abandon() noexcept { pending_ = false; }

  /// True while a transaction is outstanding.
  [[nodiscard]] bool pending() const noexcept { return pending_; }
  /// Id of the most recently begun transaction (0 before the first).
  [[nodiscard]] std::uint16_t last_id() const noexcept { return last_id_; }
  /// Replies dropped as kStale so far.
  [[nodiscard]] std::size_t stale_count() const noexcept { return stale_; }
  /// Replies dropped as kUnknown so far.
  [[nodiscard]] std::size_t unknown_count() const noexcept { return unknown_; }

 private:
  std::uint16_t last_id_ = 0;
  std::uint32_t issued_ = 0;  // ids issued, saturating at kStaleWindow
  bool pending_ = false;
  FunctionCode function_ = FunctionCode::kIdentify;
  std::size_t stale_ = 0;
  std::size_t unknown_ = 0;
};

}  // namespace hbeam::protocol
