#pragma once
// Big-endian (network order) readers and writers over caller memory; floats as IEEE-754 binary64
// bit patterns via std::bit_cast. No reinterpret_cast, no allocation.

#include <bit>
#include <cstddef>
#include <cstdint>
#include <span>

namespace hbeam::protocol {

/// Writes big-endian values into a span; writes past the end are dropped and set overflow().
class ByteWriter {
 public:
  /// Writes into out, starting at its first byte.
  explicit ByteWriter(std::span<std::uint8_t> out) noexcept : out_(out) {}

  /// Appends one byte.
  void put_u8(std::uint8_t v) noexcept { put_be(v, 1); }
  /// Appends a 16-bit value, most significant byte first.
  void put_u16(std::uint16_t v) noexcept { put_be(v, 2); }
  /// Appends a 32-bit value, most significant byte first.
  void put_u32(std::uint32_t v) noexcept { put_be(v, 4); }
  /// Appends a 64-bit value, most significant byte first.
  void put_u64(std::uint64_t v) noexcept { put_be(v, 8); }
  /// Appends a double as its IEEE-754 binary64 bit pattern, big-endian.
  void put_f64(double v) noexcept { put_be(std::bit_cast<std::uint64_t>(v), 8); }

  /// Bytes written so far.
  [[nodiscard]] std::size_t size() const noexcept { return pos_; }
  /// True if a write did not fit.
  [[nodiscard]] bool overflow() const noexcept { return overflow_; }

 private:
  void put_be(std::uint64_t v, std::size_t n) noexcept {
    if (out_.size() - pos_ < n) {
      overflow_ = true;
      return;
    }
    for (std::size_t i = 0; i < n; ++i) {
      out_[pos_ + i] = static_cast<std::uint8_t>(v >> (8 * (n - 1 - i)));
    }
    pos_ += n;
  }

  std::span<std::uint8_t> out_;
  std::size_t pos_ = 0;
  bool overflow_ = false;
};

/// Reads big-endian values from a span; reads past the end return 0 and set underflow().
class ByteReader {
 public:
  /// Reads from in, starting at its first byte.
  explicit ByteReader(std::span<const std::uint8_t> in) noexcept : in_(in) {}

  /// Reads one byte.
  [[nodiscard]] std::uint8_t get_u8() noexcept { return static_cast<std::uint8_t>(get_be(1)); }
  /// Reads a big-endian 16-bit value.
  [[nodiscard]] std::uint16_t get_u16() noexcept { return static_cast<std::uint16_t>(get_be(2)); }
  /// Reads a big-endian 32-bit value.
  [[nodiscard]] std::uint32_t get_u32() noexcept { return static_cast<std::uint32_t>(get_be(4)); }
  /// Reads a big-endian 64-bit value.
  [[nodiscard]] std::uint64_t get_u64() noexcept { return get_be(8); }
  /// Reads a big-endian IEEE-754 binary64 bit pattern as a double.
  [[nodiscard]] double get_f64() noexcept { return std::bit_cast<double>(get_be(8)); }

  /// Skips n bytes (sets underflow() if fewer remain).
  void skip(std::size_t n) noexcept {
    if (in_.size() - pos_ < n) {
      underflow_ = true;
      pos_ = in_.size();
      return;
    }
    pos_ += n;
  }

  /// Bytes not yet read.
  [[nodiscard]] std::size_t remaining() const noexcept { return in_.size() - pos_; }
  /// True if a read ran past the end.
  [[nodiscard]] bool underflow() const noexcept { return underflow_; }

 private:
  std::uint64_t get_be(std::size_t n) noexcept {
    if (in_.size() - pos_ < n) {
      underflow_ = true;
      pos_ = in_.size();
      return 0;
    }
    std::uint64_t v = 0;
    for (std::size_t i = 0; i < n; ++i) {
      v = (v << 8) | in_[pos_ + i];
    }
    pos_ += n;
    return v;
  }

  std::span<const std::uint8_t> in_;
  std::size_t pos_ = 0;
  bool underflow_ = false;
};

}  // namespace hbeam::protocol
