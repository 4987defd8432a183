#pragma once
/// @file Strict command-line value parsing shared by the client programs: a bad value is one clear
/// message that names the flag.

#include <cmath>
#include <cstddef>
#include <stdexcept>
#include <string>

namespace hbeam::cli {

/// A bad command-line value; what() names the flag and the value.
class ArgError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// A whole number in [lo, hi], all of `text`; throws ArgError.
inline unsigned long long parse_whole(const std::string& text, const std::string& flag, unsigned long long lo,
                                      unsigned long long hi) {
  std::size_t used = 0;
  unsigned long long value = 0;
  try {
    value = std::stoull(text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (text.empty() || text[0] == '-' || used != text.size() || value < lo || value > hi) {
    throw ArgError(flag + " takes a whole number from " + std::to_string(lo) + " to " + std::to_string(hi) +
                   " (got '" + text + "')");
  }
  return value;
}

/// A finite number, all of `text`; throws ArgError.
inline double parse_number(const std::string& text, const std::string& flag) {
  std::size_t used = 0;
  double value = 0.0;
  try {
    value = std::stod(text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used != text.size() || !std::isfinite(value))
    throw ArgError(flag + " takes a number (got '" + text + "')");
  return value;
}

/// A range of plate counts, "A-B" or "A".
struct PlateRange {
  std::size_t min = 0;  ///< Fewest plates.
  std::size_t max = 0;  ///< Most plates.
};

/// Parses --plates A-B (or A) with 1 <= A <= B <= most; throws ArgError.
inline PlateRange parse_plates(const std::string& text, const std::string& flag, std::size_t most) {
  const auto dash = text.find('-');
  const std::string lo = dash == std::string::npos ? text : text.substr(0, dash);
  const std::string hi = dash == std::string::npos ? text : text.substr(dash + 1);
  PlateRange r{static_cast<std::size_t>(parse_whole(lo, flag, 1, most)),
               static_cast<std::size_t>(parse_whole(hi, flag, 1, most))};
  if (r.min > r.max) throw ArgError(flag + " takes A-B with A <= B (got '" + text + "')");
  return r;
}

}  // namespace hbeam::cli
