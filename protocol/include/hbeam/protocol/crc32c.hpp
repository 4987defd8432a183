#pragma once
// CRC-32C (Castagnoli): reflected polynomial 0x82F63B78, init 0xFFFFFFFF, final xor 0xFFFFFFFF.

#include <cstdint>
#include <span>

namespace hbeam::protocol {

/// CRC-32C of data (table-driven, one byte at a time); crc32c("123456789") == 0xE3069283.
[[nodiscard]] std::uint32_t crc32c(std::span<const std::uint8_t> data) noexcept;

/// Continues a CRC-32C: pass the previous result as crc (0 to start) to checksum data in pieces.
[[nodiscard]] std::uint32_t crc32c_update(std::uint32_t crc, std::span<const std::uint8_t> data) noexcept;

}  // namespace hbeam::protocol
