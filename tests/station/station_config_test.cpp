#include "hbeam/station/station_config.hpp"

#include <gtest/gtest.h>

#include <stdexcept>
#include <string>

namespace hbeam::station {
namespace {

using protocol::StationRole;

// Expects validate() to throw std::invalid_argument whose message names `field`.
void expect_bad(const StationConfig& c, const std::string& field) {
  try {
    c.validate();
    ADD_FAILURE() << "no exception for " << field;
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
  }
}

TEST(StationConfig, GripperDefaults) {
  const StationConfig g = StationConfig::defaults(StationRole::kGripper, 0);
  EXPECT_EQ(g.track_min, 0.0);
  EXPECT_EQ(g.track_max, 8.0);
  EXPECT_EQ(g.home_y, 0.0);
  EXPECT_EQ(g.vmax, 2.0);
  EXPECT_EQ(g.step_dt, 0.1);
  EXPECT_EQ(g.grip_steps, 10);
  EXPECT_EQ(g.rivet_steps, 20);
  EXPECT_EQ(g.weld_steps, 20);
  EXPECT_EQ(g.watchdog.count(), 300);
  EXPECT_EQ(g.time_scale, 1.0);
}

TEST(StationConfig, WelderDefaults) {
  for (const std::uint8_t id : {std::uint8_t{1}, std::uint8_t{3}}) {  // W1, W3: low
    const StationConfig w = StationConfig::defaults(StationRole::kWelder, id);
    EXPECT_EQ(w.track_min, 0.0);
    EXPECT_EQ(w.track_max, 7.0);
    EXPECT_EQ(w.home_y, 0.0);
    EXPECT_EQ(w.vmax, 3.0);
  }
  for (const std::uint8_t id : {std::uint8_t{2}, std::uint8_t{4}}) {  // W2, W4: high
    const StationConfig w = StationConfig::defaults(StationRole::kWelder, id);
    EXPECT_EQ(w.track_min, 1.0);
    EXPECT_EQ(w.track_max, 8.0);
    EXPECT_EQ(w.home_y, 8.0);
    EXPECT_EQ(w.vmax, 3.0);
  }
}

TEST(StationConfig, WelderIdOutsideOneToFourThrows) {
  EXPECT_THROW(static_cast<void>(StationConfig::defaults(StationRole::kWelder, 0)), std::invalid_argument);
  EXPECT_THROW(static_cast<void>(StationConfig::defaults(StationRole::kWelder, 5)), std::invalid_argument);
  EXPECT_THROW(static_cast<void>(StationConfig::defaults(StationRole::kGripper, 255)), std::invalid_argument);
}

TEST(StationConfig, BadFieldsAreNamed) {
  const StationConfig ok = StationConfig::defaults(StationRole::kGripper, 0);
  StationConfig c = ok;
  c.track_max = 0.0;
  expect_bad(c, "track_max");
  c = ok;
  c.home_y = 9.0;
  expect_bad(c, "home_y");
  c = ok;
  c.vmax = 0.0;
  expect_bad(c, "vmax");
  c = ok;
  c.step_dt = -0.1;
  expect_bad(c, "step_dt");
  c = ok;
  c.grip_steps = 0;
  expect_bad(c, "grip_steps");
  c = ok;
  c.rivet_steps = 0;
  expect_bad(c, "rivet_steps");
  c = ok;
  c.weld_steps = 0;
  expect_bad(c, "weld_steps");
  c = ok;
  c.watchdog = std::chrono::milliseconds(0);
  expect_bad(c, "watchdog");
  c = ok;
  c.time_scale = 0.0;
  expect_bad(c, "time_scale");
  c = ok;
  c.time_scale = 1e6;
  expect_bad(c, "time_scale");
  c = ok;
  c.role = static_cast<StationRole>(7);
  expect_bad(c, "role");
}

}  // namespace
}  // namespace hbeam::station
