#pragma once
/// @file Frames as the protocol README writes them: hex byte pairs, for the golden-vector tests.

#include <cstdint>
#include <span>
#include <sstream>
#include <string>
#include <vector>

namespace hbeam::protocol::golden {

/// The bytes of whitespace-separated hex pairs ("aa 01 ...").
inline std::vector<std::uint8_t> hex(const std::string& s) {
  std::vector<std::uint8_t> out;
  std::istringstream in(s);
  std::string byte;
  while (in >> byte) out.push_back(static_cast<std::uint8_t>(std::stoul(byte, nullptr, 16)));
  return out;
}

/// Lower-case hex pairs, separated by separator (none, or " " so that a mismatch reads like the spec).
inline std::string to_hex(std::span<const std::uint8_t> b, const char* separator = "") {
  static constexpr char kDigits[] = "0123456789abcdef";
  std::string s;
  for (const std::uint8_t x : b) {
    if (!s.empty()) s += separator;
    s += kDigits[x >> 4];
    s += kDigits[x & 0xF];
  }
  return s;
}

}  // namespace hbeam::protocol::golden
