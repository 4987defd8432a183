#include "hbeam/sim/cell_params.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

namespace hbeam::sim {
namespace {

using ::testing::HasSubstr;

std::string error_of(const nlohmann::json& json) {
  try {
    (void)CellParams::from_json(json);
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "";
}

TEST(CellParams, DefaultsAreTheSpecs) {
  const CellParams p;
  EXPECT_DOUBLE_EQ(p.beam_length, 8.0);
  EXPECT_DOUBLE_EQ(p.safe_separation, 1.0);
  EXPECT_DOUBLE_EQ(p.dt, 0.1);
  EXPECT_DOUBLE_EQ(p.gripper_speed, 2.0);
  EXPECT_DOUBLE_EQ(p.welder_speed, 3.0);
  EXPECT_EQ(p.rivet_weld_steps, 20);
  EXPECT_EQ(p.grip_steps, 10);
  EXPECT_DOUBLE_EQ(p.arrival_tolerance, 0.1);
  EXPECT_EQ(p.max_steps, 2500);
  EXPECT_DOUBLE_EQ(p.min_plate_spacing, 0.2);
  EXPECT_EQ(p.max_plates, 32);
  EXPECT_DOUBLE_EQ(p.reward.gamma, 0.995);  // The rMAPPO trainer's discount.
  EXPECT_NO_THROW(p.validate());
}

TEST(CellParams, ParsesEveryKeyAndRoundTrips) {
  CellParams p;
  p.beam_length = 10.0;
  p.welder_speed = 2.5;
  p.grip_steps = 12;
  p.reward.step_penalty = 0.2;
  p.reward.gamma = 0.99;
  const CellParams q = CellParams::from_json(p.to_json());
  EXPECT_EQ(q.to_json(), p.to_json());
  EXPECT_DOUBLE_EQ(q.beam_length, 10.0);
  EXPECT_EQ(q.grip_steps, 12);
  EXPECT_DOUBLE_EQ(q.reward.step_penalty, 0.2);
  EXPECT_DOUBLE_EQ(q.reward.gamma, 0.99);
  for (const char* key : {"gripper_distance_weight", "welder_distance_weight", "arrival_weight", "cooperation_bonus",
                          "step_penalty", "unfinished_plate_penalty", "collision_penalty", "gamma"})
    EXPECT_TRUE(p.to_json()["reward"].contains(key)) << key;
  EXPECT_EQ(p.to_json()["reward"].size(), 8u);
}

TEST(CellParams, MissingKeysKeepDefaults) {
  const CellParams p = CellParams::from_json(nlohmann::json::parse(R"({"max_steps": 3000})"));
  EXPECT_EQ(p.max_steps, 3000);
  EXPECT_DOUBLE_EQ(p.gripper_speed, 2.0);
}

TEST(CellParams, BadValuesNameTheKey) {
  EXPECT_THAT(error_of({{"gripper_speed", -2.0}}), HasSubstr("'gripper_speed' must be a positive number"));
  EXPECT_THAT(error_of({{"welder_speed", 0}}), HasSubstr("'welder_speed'"));
  EXPECT_THAT(error_of({{"safe_separation", 9.0}}),
              HasSubstr("'safe_separation' must be less than beam_length"));
  EXPECT_THAT(error_of({{"grip_steps", 0}}), HasSubstr("'grip_steps' must be at least 1"));
  EXPECT_THAT(error_of({{"grip_steps", 2.5}}), HasSubstr("'grip_steps' must be an integer"));
  EXPECT_THAT(error_of({{"dt", "fast"}}), HasSubstr("'dt' must be a number"));
  EXPECT_THAT(error_of({{"max_plates", 33}}), HasSubstr("'max_plates' must be between 1 and 32"));
  EXPECT_THAT(error_of({{"gripper_home", 8.5}}), HasSubstr("'gripper_home'"));
  EXPECT_THAT(error_of({{"arrival_tolerance", 0.15}}), HasSubstr("'arrival_tolerance' must be at most half"));
  EXPECT_THAT(error_of({{"reward", {{"step_penalty", -1.0}}}}), HasSubstr("'reward.step_penalty'"));
  EXPECT_THAT(error_of({{"reward", {{"gamma", 0.0}}}}), HasSubstr("'reward.gamma' must be in (0, 1]"));
  EXPECT_THAT(error_of({{"reward", {{"gamma", 1.5}}}}), HasSubstr("'reward.gamma'"));
  // A crash must cost more than the most the shaping can pay back (|Phi| <= w_G + 2 w_W).
  EXPECT_THAT(error_of({{"reward", {{"collision_penalty", 1.0}}}}),
              HasSubstr("'reward.collision_penalty' must be at least"));
}

TEST(CellParams, ValuesWhoseStepCountsOverflowAreRefused) {
  // Found by cell_params_fuzzer: a 3e41 m beam made the lower bound's step count overflow int.
  EXPECT_THAT(error_of({{"beam_length", 3e41}}), HasSubstr("'beam_length' must be at most 1000 m"));
  EXPECT_THAT(error_of({{"welder_speed", 1e-9}}), HasSubstr("'welder_speed' is too slow"));
  EXPECT_THAT(error_of({{"dt", 1e-12}}), HasSubstr("'gripper_speed' is too slow"));
  EXPECT_THAT(error_of({{"dt", 60.0}}), HasSubstr("'dt' must be at most 10 s"));
  EXPECT_THAT(error_of({{"max_steps", 20'000'000}}), HasSubstr("'max_steps' must be between 1 and"));
  EXPECT_THAT(error_of({{"max_steps", 2'000'000'000}}), HasSubstr("'max_steps' is out of range"));
}

TEST(CellParams, UnknownKeysAreErrors) {
  EXPECT_THAT(error_of({{"beam_lenght", 8.0}}), HasSubstr("unknown cell parameter 'beam_lenght'"));
  EXPECT_THAT(error_of({{"reward", {{"bonus", 1.0}}}}), HasSubstr("unknown cell parameter 'reward.bonus'"));
  // The old reward's non-potential terms are refused with the reason.
  for (const char* key : {"gripper_idle_bonus", "separation_weight", "separation_margin"})
    EXPECT_THAT(error_of({{"reward", {{key, 0.05}}}}), HasSubstr("' was removed")) << key;
  EXPECT_THAT(error_of(nlohmann::json::array()), HasSubstr("must be a JSON object"));
}

TEST(CellParams, MissingFileIsAnError) {
  EXPECT_THROW((void)CellParams::from_file("/nonexistent/cell.json"), ConfigError);
}

}  // namespace
}  // namespace hbeam::sim
