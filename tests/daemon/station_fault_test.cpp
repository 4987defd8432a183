// A station killed mid-job and restarted: the cell stops safely (fault latched, the others stopped and
// SAFE), reconnects, resumes after an authorised reset and resume, and finishes every plate exactly
// once. And the token: every command that changes the cell is refused without the right one.

#include "hbeam/daemon/daemon.hpp"  // first: Asio headers

#include <gtest/gtest.h>

#include <map>
#include <memory>
#include <thread>

#include "hbeam/daemon/emulated_stations.hpp"
#include "running_daemon.hpp"
#include "test_support.hpp"

namespace hbeam::daemon {
namespace {

namespace asio = boost::asio;
using asio::ip::tcp;
using nlohmann::json;
using test::LineClient;
using test::query;
using test::TempDir;
using test::wait_status;
using namespace std::chrono_literals;

constexpr double kTimeScale = test::test_time_scale(25.0);

/// Five stations on their own io_context and thread, like separate machines; one can be killed and
/// started again on the same port.
using Stations = EmulatedStations;

DaemonConfig base_config(const TempDir& dir) {
  DaemonConfig c;
  c.time_scale = kTimeScale;
  c.status_port = 0;
  c.twin_port = 0;
  c.web_port = 0;
  c.db = dir.file("record.db");
  c.token_file = dir.file("token");
  c.backoff_min = 50ms;
  c.backoff_max = 200ms;
  return c;
}

using test::RunningDaemon;

bool all_operational(const json& s) {
  for (const auto& r : s["robots"])
    if (r["state"] != "OPERATIONAL") return false;
  return true;
}

/// Kills the station of `victim` ("G" or the cooperating welder) while G and a welder cooperate on a plate.
void run_kill_scenario(bool kill_gripper) {
  TempDir dir;
  DaemonConfig cfg = base_config(dir);
  Stations stations(cfg);
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
    cfg.stations[i].host = "127.0.0.1";
    cfg.stations[i].port = stations.port(i);
  }
  RunningDaemon d(cfg);
  LineClient c;
  ASSERT_TRUE(c.connect(d->status_port()));
  ASSERT_TRUE(wait_status(c, all_operational, 20s));
  const std::string tok = d->token();

  constexpr int kPlates = 6;
  auto r = test::request_when_ready(c, {{"cmd", "job.start"}, {"count", kPlates}, {"seed", 5}, {"token", tok}}, 20s);
  ASSERT_TRUE(r && (*r)["ok"].get<bool>()) << (r ? r->dump() : "no reply");

  // Mid-job, while a plate is being riveted and welded (its programs are running on the stations).
  auto s = wait_status(
      c,
      [](const json& x) {
        if (!x["job"].is_object() || x["job"]["plates_done"].get<int>() < 1) return false;
        if (x["job"]["gripper_phase"] != "cooperating") return false;
        for (const auto& rb : x["robots"])
          if (rb["program"] == "weld") return true;
        return false;
      },
      60s);
  ASSERT_TRUE(s && (*s)["job"].is_object()) << (s ? s->dump() : "");
  std::size_t victim = 0;
  if (!kill_gripper) {
    for (std::size_t i = 1; i < sim::kAgentCount; ++i)
      if ((*s)["robots"][i]["program"] == "weld") victim = i;
    ASSERT_NE(victim, 0U);
  }
  const std::string victim_name = cfg.stations[victim].name;
  stations.stop(victim);  // it loses power
  std::this_thread::sleep_for(100ms);
  stations.restart(victim);  // and is powered on again on the same port

  // The cell stops safely: a latched link fault naming the station, the other stations stopped in SAFE.
  s = wait_status(c, [](const json& x) { return x["state"] == "fault"; }, 10s);
  ASSERT_TRUE(s && (*s)["state"] == "fault") << (s ? s->dump() : "");
  EXPECT_EQ((*s)["fault"]["code"], "link_lost");
  EXPECT_NE((*s)["fault"]["message"].get<std::string>().find(victim_name), std::string::npos) << s->dump();
  s = wait_status(
      c,
      [&](const json& x) {
        for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
          const auto& rb = x["robots"][i];
          if (rb["link"] != "up" || rb["state"] != "SAFE" || rb["y"] != rb["target_y"]) return false;
        }
        return true;
      },
      20s);  // the victim reconnects too (it powers on in INIT and is brought to SAFE)
  ASSERT_TRUE(s) << "no status";
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
    const auto& rb = (*s)["robots"][i];
    EXPECT_EQ(rb["link"], "up") << i;
    EXPECT_EQ(rb["state"], "SAFE") << i;
    EXPECT_EQ(rb["y"], rb["target_y"]) << "robot " << i << " still moving";
  }
  EXPECT_EQ((*s)["state"], "fault") << "the fault stays latched after the reconnect";

  // Neither resume nor a new job without reset; reset and resume need the token.
  r = c.request({{"cmd", "job.resume"}, {"token", tok}});
  ASSERT_TRUE(r);
  EXPECT_FALSE((*r)["ok"].get<bool>());
  r = c.request({{"cmd", "reset"}, {"token", "not-the-token"}});
  ASSERT_TRUE(r);
  EXPECT_FALSE((*r)["ok"].get<bool>());
  r = test::request_when_ready(c, {{"cmd", "reset"}, {"token", tok}}, 10s);
  ASSERT_TRUE(r && (*r)["ok"].get<bool>()) << r->dump();
  EXPECT_EQ((*r)["result"]["state"], "paused");
  r = c.request({{"cmd", "job.resume"}, {"token", tok}});
  ASSERT_TRUE(r && (*r)["ok"].get<bool>()) << r->dump();

  s = wait_status(c, [](const json& x) { return x["state"] == "idle" && x["last_job"].is_object(); }, 90s);
  ASSERT_TRUE(s && (*s)["last_job"].is_object()) << (s ? s->dump() : "");
  EXPECT_EQ((*s)["last_job"]["status"], "done");
  EXPECT_EQ(d.stop(), 0);

  // The record: every plate done exactly once; the fault recorded and cleared.
  const auto done = query(cfg.db, "SELECT idx FROM plates WHERE status='done'");
  EXPECT_EQ(done.size(), static_cast<std::size_t>(kPlates));
  std::map<std::string, int> n;
  for (const auto& row : query(cfg.db, "SELECT plate FROM events WHERE kind='plate.done'")) ++n[row[0]];
  EXPECT_EQ(n.size(), static_cast<std::size_t>(kPlates));
  for (const auto& [plate, k] : n) EXPECT_EQ(k, 1) << "plate " << plate;
  // No plate started again after it was done.
  const auto restarted = query(cfg.db, "SELECT e.plate FROM events e, events d WHERE e.kind='plate.start' AND "
                                       "d.kind='plate.done' AND e.plate=d.plate AND e.id > d.id");
  EXPECT_TRUE(restarted.empty());
  const auto faults = query(cfg.db, "SELECT code, cleared_at FROM faults");
  ASSERT_EQ(faults.size(), 1U);
  EXPECT_EQ(faults[0][0], "link_lost");
  EXPECT_FALSE(faults[0][1].empty());
  EXPECT_EQ(query(cfg.db, "SELECT status FROM jobs")[0][0], "done");
}

TEST(StationFault, WelderKilledWhileWeldingThenRestarted) { run_kill_scenario(false); }

TEST(StationFault, GripperKilledWhileRivetingThenRestarted) { run_kill_scenario(true); }

// All but estop: a stop needs no token (access_test.cpp).
TEST(StationFault, EveryCellChangingCommandNeedsTheToken) {
  TempDir dir;
  DaemonConfig cfg = base_config(dir);
  cfg.emulate = true;
  RunningDaemon d(cfg);
  LineClient c;
  ASSERT_TRUE(c.connect(d->status_port()));
  ASSERT_TRUE(wait_status(c, all_operational, 20s));
  const std::vector<json> commands = {
      {{"cmd", "job.start"}, {"count", 2}, {"seed", 1}},
      {{"cmd", "job.start"}, {"plates", {{{"side", 0}, {"y", 2.0}}}}},
      {{"cmd", "job.pause"}},
      {{"cmd", "job.resume"}},
      {{"cmd", "reset"}},
  };
  const std::string tok = d->token();
  const std::vector<json> bad_tokens = {nullptr, "", "wrong", tok + "x", tok.substr(1), 42, json::array({tok})};
  for (const auto& cmd : commands) {
    for (const auto& t : bad_tokens) {
      json req = cmd;
      if (!t.is_null()) req["token"] = t;
      const auto r = c.request(req);
      ASSERT_TRUE(r) << req.dump();
      EXPECT_FALSE((*r)["ok"].get<bool>()) << req.dump();
      EXPECT_NE((*r).value("error", std::string()).find("token"), std::string::npos) << req.dump() << " -> " << r->dump();
    }
  }
  // The cell is unharmed: idle, no fault, no job recorded; reads need no token.
  const auto st = c.request({{"cmd", "status"}});
  ASSERT_TRUE(st && (*st)["ok"].get<bool>());
  EXPECT_EQ((*st)["result"]["state"], "idle");
  EXPECT_TRUE((*st)["result"]["fault"].is_null());
  EXPECT_TRUE(query(cfg.db, "SELECT id FROM jobs").empty());
  EXPECT_TRUE(query(cfg.db, "SELECT id FROM faults").empty());
  for (const char* read : {"metrics", "history"}) {
    const auto r = c.request({{"cmd", read}});
    ASSERT_TRUE(r);
    EXPECT_TRUE((*r)["ok"].get<bool>()) << read;
  }
  // With the token the same commands go through (estop then reset).
  auto r = c.request({{"cmd", "estop"}, {"reason", "token test"}, {"token", tok}});
  ASSERT_TRUE(r && (*r)["ok"].get<bool>()) << r->dump();
  auto s = wait_status(c, [](const json& x) { return x["state"] == "fault"; }, 10s);
  ASSERT_TRUE(s);
  EXPECT_NE((*s)["fault"]["message"].get<std::string>().find("token test"), std::string::npos);
  r = test::request_when_ready(c, {{"cmd", "reset"}, {"token", tok}}, 10s);
  ASSERT_TRUE(r && (*r)["ok"].get<bool>()) << r->dump();
}

}  // namespace
}  // namespace hbeam::daemon
