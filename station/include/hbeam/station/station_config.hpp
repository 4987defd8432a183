#pragma once
// Configuration of one emulated robot station, with the work cell's defaults (shared/spec/workcell.md).

#include <chrono>
#include <cstdint>

#include "hbeam/protocol/codes.hpp"

namespace hbeam::station {

/// Everything that fixes one station's behaviour. Times are station (scaled) time unless noted.
struct StationConfig {
  protocol::StationRole role = protocol::StationRole::kGripper;  ///< gripper G or welder W1..W4
  std::uint8_t id = 0;                                           ///< station id on the wire (not kAnyStation)
  double track_min = 0.0;                                        ///< lowest base y, m
  double track_max = 8.0;                                        ///< highest base y, m
  double home_y = 0.0;                                           ///< power-on and home position, m
  double vmax = 2.0;                                             ///< top base speed, m/s
  double step_dt = 0.1;                                          ///< one kinematic step, s of station time
  std::uint16_t grip_steps = 10;                                 ///< duration of the grip program, steps
  std::uint16_t rivet_steps = 20;                                ///< duration of the rivet program, steps
  std::uint16_t weld_steps = 20;                                 ///< duration of the weld program, steps
  /// In-position window, m: a program asked for while the base closes in on its target starts once the
  /// base is this near it, and the base finishes positioning as it starts (the cell's arrival rule).
  double in_position_window = 0.1;
  std::chrono::milliseconds watchdog{300};  ///< silence from the master that drops OPERATIONAL to SAFE
  double time_scale = 1.0;                  ///< station seconds per wall second (server only; 1 = real time)

  /// The spec's defaults for a role and id: G (any id) track [0, 8], home 0, vmax 2.0; welders vmax 3.0,
  /// id 1 (W1) and 3 (W3) low: track [0, 7], home 0; id 2 (W2) and 4 (W4) high: track [1, 8], home 8.
  /// Throws std::invalid_argument naming the field for a welder id outside 1..4 or id kAnyStation.
  [[nodiscard]] static StationConfig defaults(protocol::StationRole role, std::uint8_t id);

  /// Throws std::invalid_argument whose message names the first bad field; returns normally otherwise.
  void validate() const;

  /// Field-wise equality.
  friend bool operator==(const StationConfig&, const StationConfig&) = default;
};

/// Largest accepted time_scale (one 0.1 s step every 100 us of wall time).
inline constexpr double kMaxTimeScale = 1000.0;

}  // namespace hbeam::station
