#pragma once
/// @file Splitting a byte stream into JSON lines: the framing of the status and twin streams. No I/O,
/// in the manner of Asio's request parsers: each call reports a line, a line that was too long, or
/// that more bytes are needed.

#include <cstddef>
#include <string>
#include <string_view>

namespace hbeam::daemon {

/// Lines of at most max_line bytes ("\n" or "\r\n" ended). A longer line is dropped as it arrives,
/// so memory stays bounded, and reported once when its end is seen. A line holding a NUL byte is
/// reported as such: text after a NUL is never silently lost by a C-string consumer.
class LineFramer {
 public:
  /// What next() found.
  enum class Result {
    kLine,      ///< line() holds a complete line (possibly empty), without its line end
    kTooLong,   ///< a line longer than max_line ended; its bytes were dropped
    kNulByte,   ///< a line holding a NUL byte ended; line() holds it, to be refused, never truncated
    kNeedMore,  ///< data is used up in the middle of a line
  };

  /// A framer for lines of at most max_line bytes.
  explicit LineFramer(std::size_t max_line) noexcept : max_line_(max_line) {}

  /// Consumes data (advancing it) up to the end of the next line.
  [[nodiscard]] Result next(std::string_view& data);
  /// The line of the last kLine; valid until the next call.
  [[nodiscard]] const std::string& line() const noexcept { return line_; }
  /// True while part of a line has arrived but not its end (the line deadline runs).
  [[nodiscard]] bool mid_line() const noexcept { return !complete_ && (discarding_ || !line_.empty()); }
  /// The longest line accepted.
  [[nodiscard]] std::size_t max_line() const noexcept { return max_line_; }

 private:
  std::size_t max_line_;
  std::string line_;
  bool discarding_ = false;  // inside a line that is too long
  bool complete_ = false;    // line_ holds the last complete line; cleared on the next call
};

}  // namespace hbeam::daemon
