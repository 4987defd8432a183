#include "hbeam/station/station_config.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

namespace hbeam::station {
namespace {

[[noreturn]] void bad(const char* field, const std::string& why) {
  throw std::invalid_argument(std::string("StationConfig.") + field + ": " + why);
}

}  // namespace

StationConfig StationConfig::defaults(protocol::StationRole role, std::uint8_t id) {
  StationConfig c;
  c.role = role;
  c.id = id;
  if (role == protocol::StationRole::kWelder) {
    if (id < 1 || id > 4) bad("id", "a welder's id must be 1..4 (W1..W4), got " + std::to_string(id));
    c.vmax = 3.0;
    const bool low = (id % 2) == 1;  // W1, W3 low; W2, W4 high
    c.track_min = low ? 0.0 : 1.0;
    c.track_max = low ? 7.0 : 8.0;
    c.home_y = low ? 0.0 : 8.0;
  }
  c.validate();
  return c;
}

void StationConfig::validate() const {
  if (!protocol::is_valid_station_role(static_cast<std::uint8_t>(role))) bad("role", "not gripper or welder");
  if (id == protocol::kAnyStation) bad("id", "255 is reserved for 'any station'");
  if (!std::isfinite(track_min) || !std::isfinite(track_max)) bad("track_min", "track bounds must be finite");
  if (!(track_min < track_max)) {
    bad("track_max",
        "must exceed track_min (" + std::to_string(track_min) + "), got " + std::to_string(track_max));
  }
  if (!std::isfinite(home_y) || home_y < track_min || home_y > track_max) {
    bad("home_y", "must lie in [track_min, track_max], got " + std::to_string(home_y));
  }
  if (!std::isfinite(vmax) || !(vmax > 0.0)) bad("vmax", "must be > 0, got " + std::to_string(vmax));
  if (!std::isfinite(step_dt) || !(step_dt > 0.0))
    bad("step_dt", "must be > 0, got " + std::to_string(step_dt));
  if (!std::isfinite(in_position_window) || in_position_window < 0.0 || in_position_window > 1.0)
    bad("in_position_window", "must be in [0, 1] m, got " + std::to_string(in_position_window));
  if (grip_steps == 0) bad("grip_steps", "must be >= 1");
  if (rivet_steps == 0) bad("rivet_steps", "must be >= 1");
  if (weld_steps == 0) bad("weld_steps", "must be >= 1");
  if (watchdog.count() <= 0) bad("watchdog", "must be > 0 ms, got " + std::to_string(watchdog.count()));
  if (!std::isfinite(time_scale) || !(time_scale > 0.0) || time_scale > kMaxTimeScale) {
    bad("time_scale", "must be in (0, 1000], got " + std::to_string(time_scale));
  }
}

}  // namespace hbeam::station
