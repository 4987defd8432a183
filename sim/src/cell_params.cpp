#include "hbeam/sim/cell_params.hpp"

#include <cmath>
#include <fstream>
#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>

namespace hbeam::sim {
namespace {

std::string format_number(double value) {
  std::ostringstream out;
  out << value;
  return out.str();
}

void require(bool condition, const std::string& key, const std::string& rule, double value) {
  if (!condition)
    throw ConfigError("cell parameter '" + key + "' " + rule + " (got " + format_number(value) + ")");
}

void require_positive(double value, const std::string& key) {
  require(std::isfinite(value) && value > 0.0, key, "must be a positive number", value);
}

void require_non_negative(double value, const std::string& key) {
  require(std::isfinite(value) && value >= 0.0, key, "must be a non-negative number", value);
}

void read_number(const nlohmann::json& json, const std::string& key, double& out) {
  if (!json.is_number()) throw ConfigError("cell parameter '" + key + "' must be a number");
  out = json.get<double>();
}

void read_integer(const nlohmann::json& json, const std::string& key, int& out) {
  if (!json.is_number_integer()) throw ConfigError("cell parameter '" + key + "' must be an integer");
  const auto value = json.get<long long>();
  if (value < -1'000'000'000LL || value > 1'000'000'000LL) {
    throw ConfigError("cell parameter '" + key + "' is out of range");
  }
  out = static_cast<int>(value);
}

using Reader = std::function<void(const nlohmann::json&)>;

void read_object(const nlohmann::json& json, const std::string& prefix,
                 const std::map<std::string, Reader>& readers) {
  if (!json.is_object()) {
    throw ConfigError(prefix.empty() ? "cell parameters must be a JSON object"
                                     : "cell parameter '" + prefix + "' must be a JSON object");
  }
  for (const auto& [key, value] : json.items()) {
    const auto it = readers.find(key);
    if (it == readers.end()) {
      throw ConfigError("unknown cell parameter '" + (prefix.empty() ? key : prefix + "." + key) + "'");
    }
    it->second(value);
  }
}

}  // namespace

// Longest step count any parameter may imply.
constexpr int kMaxStepLimit = 10'000'000;

void CellParams::validate() const {
  require_positive(beam_length, "beam_length");
  require_positive(safe_separation, "safe_separation");
  require(safe_separation < beam_length, "safe_separation", "must be less than beam_length", safe_separation);
  require_positive(dt, "dt");
  require_positive(gripper_speed, "gripper_speed");
  require_positive(welder_speed, "welder_speed");
  require(rivet_weld_steps >= 1, "rivet_weld_steps", "must be at least 1", rivet_weld_steps);
  require(grip_steps >= 1, "grip_steps", "must be at least 1", grip_steps);
  require_positive(arrival_tolerance, "arrival_tolerance");
  require(max_steps >= 1 && max_steps <= kMaxStepLimit, "max_steps",
          "must be between 1 and " + std::to_string(kMaxStepLimit), max_steps);
  // Bounds that keep every step count the rules derive within int (a fuzzer found the overflow).
  require(beam_length <= 1000.0, "beam_length", "must be at most 1000 m", beam_length);
  require(dt <= 10.0, "dt", "must be at most 10 s", dt);
  require(beam_length / (gripper_speed * dt) <= kMaxStepLimit, "gripper_speed",
          "is too slow: crossing the beam would take more than " + std::to_string(kMaxStepLimit) + " steps",
          gripper_speed);
  require(beam_length / (welder_speed * dt) <= kMaxStepLimit, "welder_speed",
          "is too slow: crossing the beam would take more than " + std::to_string(kMaxStepLimit) + " steps",
          welder_speed);
  require(rivet_weld_steps <= kMaxStepLimit, "rivet_weld_steps", "is too large", rivet_weld_steps);
  require(grip_steps <= kMaxStepLimit, "grip_steps", "is too large", grip_steps);
  require_non_negative(min_plate_spacing, "min_plate_spacing");
  // Two plates on a beam must never both be "arrived at" from one position.
  require(2.0 * arrival_tolerance <= min_plate_spacing + 1e-9, "arrival_tolerance",
          "must be at most half of min_plate_spacing", arrival_tolerance);
  require(max_plates >= 1 && max_plates <= static_cast<int>(kMaxPlates), "max_plates",
          "must be between 1 and " + std::to_string(kMaxPlates), max_plates);
  require(std::isfinite(gripper_home) && gripper_home >= 0.0 && gripper_home <= beam_length, "gripper_home",
          "must lie on the track [0, beam_length]", gripper_home);
  require_non_negative(reward.gripper_distance_weight, "reward.gripper_distance_weight");
  require_non_negative(reward.welder_distance_weight, "reward.welder_distance_weight");
  require_non_negative(reward.arrival_weight, "reward.arrival_weight");
  require_non_negative(reward.cooperation_bonus, "reward.cooperation_bonus");
  require_non_negative(reward.step_penalty, "reward.step_penalty");
  require_non_negative(reward.unfinished_plate_penalty, "reward.unfinished_plate_penalty");
  require_non_negative(reward.collision_penalty, "reward.collision_penalty");
  // |Phi| <= w_G + 2 w_W + 3 w_A: a crash must cost more than any shaping it could cut short.
  require(reward.collision_penalty >= reward.gripper_distance_weight + 2.0 * reward.welder_distance_weight +
                                          3.0 * reward.arrival_weight,
          "reward.collision_penalty",
          "must be at least reward.gripper_distance_weight + 2 * reward.welder_distance_weight + 3 * "
          "reward.arrival_weight",
          reward.collision_penalty);
  require(std::isfinite(reward.gamma) && reward.gamma > 0.0 && reward.gamma <= 1.0, "reward.gamma",
          "must be in (0, 1]", reward.gamma);
}

CellParams CellParams::from_json(const nlohmann::json& json) {
  CellParams p;
  auto number = [](double& field, const char* key) {
    return Reader([&field, key](const nlohmann::json& v) { read_number(v, key, field); });
  };
  auto integer = [](int& field, const char* key) {
    return Reader([&field, key](const nlohmann::json& v) { read_integer(v, key, field); });
  };
  RewardParams& r = p.reward;
  // Keys of the old, non-potential reward stay errors, with the reason rather than just "unknown".
  auto removed = [](const char* key) {
    return Reader([key](const nlohmann::json&) {
      throw ConfigError(
          std::string("cell parameter '") + key +
          "' was removed: the reward's distance terms are potential-based now (README, Rewards)");
    });
  };
  const std::map<std::string, Reader> reward_readers = {
      {"gripper_distance_weight", number(r.gripper_distance_weight, "reward.gripper_distance_weight")},
      {"welder_distance_weight", number(r.welder_distance_weight, "reward.welder_distance_weight")},
      {"arrival_weight", number(r.arrival_weight, "reward.arrival_weight")},
      {"cooperation_bonus", number(r.cooperation_bonus, "reward.cooperation_bonus")},
      {"step_penalty", number(r.step_penalty, "reward.step_penalty")},
      {"unfinished_plate_penalty", number(r.unfinished_plate_penalty, "reward.unfinished_plate_penalty")},
      {"collision_penalty", number(r.collision_penalty, "reward.collision_penalty")},
      {"gamma", number(r.gamma, "reward.gamma")},
      {"gripper_idle_bonus", removed("reward.gripper_idle_bonus")},
      {"separation_weight", removed("reward.separation_weight")},
      {"separation_margin", removed("reward.separation_margin")},
  };
  const std::map<std::string, Reader> readers = {
      {"beam_length", number(p.beam_length, "beam_length")},
      {"safe_separation", number(p.safe_separation, "safe_separation")},
      {"dt", number(p.dt, "dt")},
      {"gripper_speed", number(p.gripper_speed, "gripper_speed")},
      {"welder_speed", number(p.welder_speed, "welder_speed")},
      {"rivet_weld_steps", integer(p.rivet_weld_steps, "rivet_weld_steps")},
      {"grip_steps", integer(p.grip_steps, "grip_steps")},
      {"arrival_tolerance", number(p.arrival_tolerance, "arrival_tolerance")},
      {"max_steps", integer(p.max_steps, "max_steps")},
      {"min_plate_spacing", number(p.min_plate_spacing, "min_plate_spacing")},
      {"max_plates", integer(p.max_plates, "max_plates")},
      {"gripper_home", number(p.gripper_home, "gripper_home")},
      {"reward", Reader([&](const nlohmann::json& v) { read_object(v, "reward", reward_readers); })},
  };
  read_object(json, "", readers);
  p.validate();
  return p;
}

CellParams CellParams::from_file(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw ConfigError("cannot open cell parameter file '" + path + "'");
  const nlohmann::json json = nlohmann::json::parse(in, nullptr, /*allow_exceptions=*/false);
  if (json.is_discarded()) throw ConfigError("cell parameter file '" + path + "' is not valid JSON");
  try {
    return from_json(json);
  } catch (const ConfigError& e) {
    throw ConfigError(path + ": " + e.what());
  }
}

nlohmann::json CellParams::to_json() const {
  return {
      {"beam_length", beam_length},
      {"safe_separation", safe_separation},
      {"dt", dt},
      {"gripper_speed", gripper_speed},
      {"welder_speed", welder_speed},
      {"rivet_weld_steps", rivet_weld_steps},
      {"grip_steps", grip_steps},
      {"arrival_tolerance", arrival_tolerance},
      {"max_steps", max_steps},
      {"min_plate_spacing", min_plate_spacing},
      {"max_plates", max_plates},
      {"gripper_home", gripper_home},
      {"reward",
       {{"gripper_distance_weight", reward.gripper_distance_weight},
        {"welder_distance_weight", reward.welder_distance_weight},
        {"arrival_weight", reward.arrival_weight},
        {"cooperation_bonus", reward.cooperation_bonus},
        {"step_penalty", reward.step_penalty},
        {"unfinished_plate_penalty", reward.unfinished_plate_penalty},
        {"collision_penalty", reward.collision_penalty},
        {"gamma", reward.gamma}}},
  };
}

}  // namespace hbeam::sim
