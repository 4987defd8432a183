#pragma once
/// @file The work cell's numbers (workcell.md), every one a parameter with the spec's default.

#include <cstddef>
#include <nlohmann/json_fwd.hpp>
#include <stdexcept>
#include <string>

namespace hbeam::sim {

/// Upper bound on plates per job; fixes the size of states and observation layouts.
inline constexpr std::size_t kMaxPlates = 32;

/// A bad configuration value; the message names the key.
class ConfigError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// The reward (README "Rewards"): the team terms of the paper's section 4.4 (time, unfinished plates,
/// welding) plus potential-based shaping gamma * Phi(s') - Phi(s) on the distances, which changes no
/// policy's ranking, so no shaping weight can make stalling pay. The paper's per-step distance terms
/// (and our old idle bonus and separation term) did: see issue #15.
struct RewardParams {
  double gripper_distance_weight = 1.0;    ///< Phi_G = -w |y_G - nearest pending plate| / L, carrying.
  double welder_distance_weight = 0.5;     ///< Phi_W = -w |y_W - its beam's next plate| / L, its server.
  /// Phi_G and Phi_W also lose this while that agent is outside the arrival tolerance of its target,
  /// so that closing the last tolerance pays in one step rather than in 0.1 m of distance.
  double arrival_weight = 1.0;
  double cooperation_bonus = 0.05;         ///< Welder: bonus per step spent riveting/welding.
  double step_penalty = 0.1;               ///< Team: subtracted every step.
  double unfinished_plate_penalty = 0.01;  ///< Team: subtracted per unfinished plate every step.
  double collision_penalty = 10.0;         ///< Team: on a collision, plus the rest of the episode's penalties.
  /// Discount of the shaping: must be the trainer's discount, or the shaping does not telescope.
  double gamma = 0.995;
};

/// Geometry, timing and rules of the cell; defaults are workcell.md's.
struct CellParams {
  double beam_length = 8.0;        ///< Usable beam length L in metres; plates lie in [0, L].
  double safe_separation = 1.0;    ///< d_safe: minimum base separation of two track mates.
  double dt = 0.1;                 ///< One timestep in seconds.
  double gripper_speed = 2.0;      ///< G's base speed v_max in m/s.
  double welder_speed = 3.0;       ///< Welders' base speed v_max in m/s.
  int rivet_weld_steps = 20;       ///< Steps G and a welder halt to rivet and weld a plate.
  int grip_steps = 10;             ///< Steps G spends gripping a new plate at home.
  double arrival_tolerance = 0.1;  ///< An agent within this distance of a target has arrived.
  int max_steps = 2500;            ///< A job not done in this many steps has failed.
  double min_plate_spacing = 0.2;  ///< Minimum distance between plates on one beam.
  int max_plates = 32;             ///< Largest accepted job (at most kMaxPlates).
  double gripper_home = 0.0;       ///< G's home, beside the plate stack.
  RewardParams reward;             ///< Shaped-reward constants.

  /// Throws ConfigError naming the first value that is out of range.
  void validate() const;

  /// Parses a JSON object (unknown keys are errors); missing keys keep their defaults.
  [[nodiscard]] static CellParams from_json(const nlohmann::json& json);

  /// Reads and parses a JSON file; throws ConfigError naming the file and the key.
  [[nodiscard]] static CellParams from_file(const std::string& path);

  /// The parameters as a JSON object, every key present.
  [[nodiscard]] nlohmann::json to_json() const;
};

}  // namespace hbeam::sim
