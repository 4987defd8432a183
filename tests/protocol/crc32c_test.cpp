#include "hbeam/protocol/crc32c.hpp"

#include <gtest/gtest.h>

#include <array>
#include <cstdint>
#include <string_view>
#include <vector>

namespace hbeam::protocol {
namespace {

std::vector<std::uint8_t> bytes(std::string_view s) {
  return {s.begin(), s.end()};
}

TEST(Crc32c, CheckValue) {
  // The standard check value of CRC-32C (RFC 3720 / iSCSI).
  EXPECT_EQ(crc32c(bytes("123456789")), 0xE3069283U);
}

TEST(Crc32c, EmptyInputIsZero) {
  EXPECT_EQ(crc32c({}), 0U);
}

TEST(Crc32c, Rfc3720Vectors) {
  // RFC 3720 appendix B.4: 32 bytes of zeros, of 0xFF, and ascending 0..31.
  std::array<std::uint8_t, 32> zeros{};
  std::array<std::uint8_t, 32> ones{};
  ones.fill(0xFF);
  std::array<std::uint8_t, 32> ascending{};
  for (std::size_t i = 0; i < ascending.size(); ++i) ascending[i] = static_cast<std::uint8_t>(i);
  EXPECT_EQ(crc32c(zeros), 0x8A9136AAU);
  EXPECT_EQ(crc32c(ones), 0x62A8AB43U);
  EXPECT_EQ(crc32c(ascending), 0x46DD794EU);
}

TEST(Crc32c, UpdateInPiecesEqualsWhole) {
  const auto data = bytes("The quick brown fox jumps over the lazy dog");
  const std::span<const std::uint8_t> all(data);
  const std::uint32_t whole = crc32c(all);
  for (std::size_t cut = 0; cut <= data.size(); ++cut) {
    EXPECT_EQ(crc32c_update(crc32c(all.first(cut)), all.subspan(cut)), whole) << "cut at " << cut;
  }
}

}  // namespace
}  // namespace hbeam::protocol
