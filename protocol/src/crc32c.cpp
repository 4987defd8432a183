#include "hbeam/protocol/crc32c.hpp"

#include <array>

namespace hbeam::protocol {
namespace {

constexpr std::uint32_t kPolynomial = 0x82F63B78U;  // 0x1EDC6F41 bit-reversed

constexpr std::array<std::uint32_t, 256> make_table() noexcept {
  std::array<std::uint32_t, 256> table{};
  for (std::uint32_t i = 0; i < 256; ++i) {
    std::uint32_t c = i;
    for (int bit = 0; bit < 8; ++bit) {
      c = (c & 1U) != 0 ? (c >> 1) ^ kPolynomial : c >> 1;
    }
    table[i] = c;
  }
  return table;
}

constexpr std::array<std::uint32_t, 256> kTable = make_table();

}  // namespace

std::uint32_t crc32c_update(std::uint32_t crc, std::span<const std::uint8_t> data) noexcept {
  std::uint32_t c = ~crc;
  for (const std::uint8_t byte : data) {
    c = kTable[(c ^ byte) & 0xFFU] ^ (c >> 8);
  }
  return ~c;
}

std::uint32_t crc32c(std::span<const std::uint8_t> data) noexcept {
  return crc32c_update(0, data);
}

}  // namespace hbeam::protocol
