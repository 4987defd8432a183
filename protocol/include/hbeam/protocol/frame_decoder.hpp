#pragma once
// A stream decoder: buffers bytes from a socket in a fixed array and yields frames one by one.

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>

#include "hbeam/protocol/frame.hpp"

namespace hbeam::protocol {

/// Incremental frame decoder over a byte stream; fixed capacity (kMaxFrameSize), never allocates.
///
/// Use: while input remains, `feed()` it (it takes what fits), then call `next()` until kNeedMore.
/// A full buffer always yields a frame or an error, so this loop always makes progress.
class FrameDecoder {
 public:
  /// Copies as many bytes of data as fit into the buffer; returns how many were taken.
  [[nodiscard]] std::size_t feed(std::span<const std::uint8_t> data) noexcept;

  /// Decodes the next frame from the buffer and drops its bytes (or the bytes skipped on an error).
  /// The returned frame's spans stay valid until the next feed() or reset().
  [[nodiscard]] DecodeResult next() noexcept;

  /// Bytes buffered and not yet decoded.
  [[nodiscard]] std::size_t buffered() const noexcept { return end_ - head_; }
  /// Number of kError results so far.
  [[nodiscard]] std::size_t error_count() const noexcept { return errors_; }
  /// Number of bytes dropped by errors so far.
  [[nodiscard]] std::size_t skipped_bytes() const noexcept { return skipped_; }
  /// Discards buffered bytes and counters.
  void reset() noexcept;

 private:
  std::array<std::uint8_t, kMaxFrameSize> buf_{};
  std::size_t head_ = 0;  // first undecoded byte
  std::size_t end_ = 0;   // one past the last buffered byte
  std::size_t errors_ = 0;
  std::size_t skipped_ = 0;
};

}  // namespace hbeam::protocol
