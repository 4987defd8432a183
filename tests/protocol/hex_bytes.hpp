#pragma once
/// @file Frames as the protocol README writes them: hex byte pairs, for the golden-vector tests.

#include <cctype>
#include <cstdint>
#include <fstream>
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

/// The whole of a text file (the protocol README); empty if it cannot be read.
inline std::string read_text(const std::string& path) {
  std::ifstream f(path);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

/// Every run of hex bytes in a Markdown text: each fenced block or `inline span` that holds only hex
/// byte pairs and whitespace (4 bytes at least), lower-cased, with the whitespace removed.
inline std::vector<std::string> hex_runs(const std::string& text) {
  std::vector<std::string> runs;
  auto consider = [&](const std::string& chunk) {
    std::string compact;
    for (const char c : chunk) {
      if (std::isspace(static_cast<unsigned char>(c))) continue;
      if (!std::isxdigit(static_cast<unsigned char>(c))) return;
      compact += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    }
    if (compact.size() >= 8 && compact.size() % 2 == 0) runs.push_back(compact);
  };
  std::size_t pos = 0;
  while ((pos = text.find('`', pos)) != std::string::npos) {
    const bool fence = text.compare(pos, 3, "```") == 0;
    const std::size_t open_len = fence ? 3 : 1;
    std::size_t begin = pos + open_len;
    if (fence) begin = text.find('\n', begin) + 1;  // skip the info string
    const std::size_t end = text.find(fence ? "```" : "`", begin);
    if (end == std::string::npos) break;
    consider(text.substr(begin, end - begin));
    pos = end + open_len;
  }
  return runs;
}

}  // namespace hbeam::protocol::golden
