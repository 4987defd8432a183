// libFuzzer harness for hbeamd's configuration loader (DaemonConfig::from_json on parsed JSON text).
//
// Checks, on arbitrary text: a bad configuration is a ConfigError and nothing else; an accepted one
// validates and survives a round trip through to_json unchanged.

#include <cstddef>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <string_view>

#include "hbeam/daemon/daemon_config.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  namespace d = hbeam::daemon;
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  const nlohmann::json json = nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (json.is_discarded()) return 0;
  d::DaemonConfig config;
  try {
    config = d::DaemonConfig::from_json(json);
    config.validate();
  } catch (const d::ConfigError&) {
    return 0;
  }
  // Accepted: the round trip must be accepted too and give the same configuration.
  const d::DaemonConfig again = d::DaemonConfig::from_json(config.to_json());
  if (again.to_json() != config.to_json()) __builtin_trap();
  return 0;
}
