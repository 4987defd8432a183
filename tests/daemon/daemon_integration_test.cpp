// hbeamd in-process with its five emulated stations over loopback TCP: whole jobs, the control
// protocol's refusals, and resuming from the production record after a restart.

#include "hbeam/daemon/daemon.hpp"  // first: Asio headers

#include <gtest/gtest.h>

#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <thread>

#include "hbeam/daemon/progress_supervisor.hpp"
#include "hbeam/sim/cell_rules.hpp"
#include "hbeam/sim/job_generator.hpp"
#include "running_daemon.hpp"
#include "test_support.hpp"

namespace hbeam::daemon {
namespace {

using nlohmann::json;
using test::LineClient;
using test::query;
using test::TempDir;
using test::wait_status;
using namespace std::chrono_literals;

DaemonConfig test_config(const TempDir& dir) {
  DaemonConfig c = test::emulated_config(dir, test::test_time_scale(25.0));
  c.max_line = 1024;
  return c;
}

using test::RunningDaemon;

bool idle_with_done_job(const json& s) {
  return s["state"] == "idle" && s["job"].is_null() && s["last_job"].is_object();
}

std::map<int, int> count_events(const std::string& db, const std::string& kind) {
  std::map<int, int> n;
  for (const auto& row : query(db, "SELECT plate FROM events WHERE kind='" + kind + "'")) ++n[std::stoi(row[0])];
  return n;
}

TEST(DaemonIntegration, WholeJobWeldsEveryPlateExactlyOnce) {
  TempDir dir;
  const DaemonConfig cfg = test_config(dir);
  RunningDaemon d(cfg);
  LineClient c;
  ASSERT_TRUE(c.connect(d->status_port()));
  // The stations come up over TCP and are brought to OPERATIONAL.
  auto s = wait_status(
      c,
      [](const json& st) {
        for (const auto& r : st["robots"])
          if (r["state"] != "OPERATIONAL") return false;
        return true;
      },
      20s);
  ASSERT_TRUE(s);
  ASSERT_EQ((*s)["state"], "idle");

  // Steps are counted ticks. Ticks an overloaded machine loses (overruns, late starts) are time the
  // stations still moved in, so the bound below allows for them; on an idle machine they are 0.
  const auto lost_ticks = [&c]() -> std::optional<std::int64_t> {
    const auto m = c.request({{"cmd", "metrics"}});
    if (!m || !(*m)["ok"].get<bool>()) return std::nullopt;
    const json& x = (*m)["result"];
    return x["overruns"].get<std::int64_t>() + x["late_periods"].get<std::int64_t>();
  };
  const auto lost_before = lost_ticks();
  ASSERT_TRUE(lost_before);

  constexpr std::size_t kPlates = 6;
  constexpr std::uint64_t kSeed = 7;
  auto r = test::request_when_ready(c, {{"cmd", "job.start"}, {"count", kPlates}, {"seed", kSeed}, {"token", d->token()}}, 20s);
  ASSERT_TRUE(r);
  ASSERT_TRUE((*r)["ok"].get<bool>()) << r->dump();
  const sim::Job job = sim::generate_job(kPlates, kSeed, cfg.cell);
  const int lb = sim::lower_bound_steps(cfg.cell, job);
  EXPECT_EQ((*r)["result"]["lb_steps"], lb);

  s = wait_status(c, idle_with_done_job, 90s);
  ASSERT_TRUE(s);
  ASSERT_TRUE(idle_with_done_job(*s)) << s->dump();
  const json last = (*s)["last_job"];
  EXPECT_EQ(last["status"], "done");
  const auto lost_after = lost_ticks();
  ASSERT_TRUE(lost_after);
  const std::int64_t lost = *lost_after - *lost_before;
  EXPECT_GE(last["makespan_steps"].get<int>() + lost, lb) << lost << " ticks lost";
  EXPECT_EQ(d.stop(), 0);

  // The record: the job's plates, every one done exactly once, by G and a welder of its side.
  const auto plates = query(cfg.db, "SELECT idx, side, y, status, gripper, welder FROM plates ORDER BY idx");
  ASSERT_EQ(plates.size(), kPlates);
  for (std::size_t i = 0; i < kPlates; ++i) {
    EXPECT_EQ(std::stoi(plates[i][1]), job[i].side);
    EXPECT_NEAR(std::stod(plates[i][2]), job[i].y, 1e-12);  // SQLite prints REAL with 15 digits
    EXPECT_EQ(plates[i][3], "done");
    EXPECT_EQ(plates[i][4], "G");
    const std::string& w = plates[i][5];
    if (job[i].side == 0)
      EXPECT_TRUE(w == "W1" || w == "W2") << w;
    else
      EXPECT_TRUE(w == "W3" || w == "W4") << w;
  }
  const auto done = count_events(cfg.db, "plate.done");
  const auto started = count_events(cfg.db, "plate.start");
  ASSERT_EQ(done.size(), kPlates);
  for (const auto& [plate, n] : done) EXPECT_EQ(n, 1) << "plate " << plate;
  for (const auto& [plate, n] : started) EXPECT_EQ(n, 1) << "plate " << plate;
  const auto jobs = query(cfg.db, "SELECT status, makespan_steps, lb_steps FROM jobs");
  ASSERT_EQ(jobs.size(), 1U);
  EXPECT_EQ(jobs[0][0], "done");
  EXPECT_EQ(std::stoi(jobs[0][1]), last["makespan_steps"].get<int>());
  EXPECT_EQ(std::stoi(jobs[0][2]), lb);
}

TEST(DaemonIntegration, BadRequestsAreRefusedAndTheConnectionStaysUsable) {
  TempDir dir;
  const DaemonConfig cfg = test_config(dir);
  RunningDaemon d(cfg);
  LineClient c;
  ASSERT_TRUE(c.connect(d->status_port()));
  auto expect_error = [&](const std::string& line, const std::string& what) {
    const auto r = c.raw(line);
    ASSERT_TRUE(r) << "no reply to " << line.substr(0, 80);
    EXPECT_FALSE((*r)["ok"].get<bool>()) << line.substr(0, 80);
    EXPECT_NE((*r)["error"].get<std::string>().find(what), std::string::npos) << r->dump();
  };
  expect_error("{not json", "malformed");
  expect_error("[1, 2]", "object");
  expect_error(R"({"x": 1})", "cmd");
  expect_error(R"({"cmd": "dance"})", "unknown command");
  expect_error(R"({"cmd": "job.start", "count": 3, "seed": 1})", "token");
  expect_error(R"({"cmd": "job.start", "count": 3, "seed": 1, "token": "wrong"})", "token");
  expect_error(R"({"cmd": "job.resume", "token": 12})", "token");
  expect_error(std::string(5000, 'x'), "too long");
  const std::string tok = d->token();
  expect_error(json{{"cmd", "job.start"}, {"count", 0}, {"token", tok}}.dump(), "count");
  expect_error(json{{"cmd", "job.start"}, {"count", 2}, {"plates", json::array()}, {"token", tok}}.dump(), "either");
  expect_error(json{{"cmd", "job.start"}, {"plates", {{{"side", 2}, {"y", 1.0}}}}, {"token", tok}}.dump(), "bad job");
  expect_error(json{{"cmd", "job.pause"}, {"token", tok}}.dump(), "no running job");
  expect_error(json{{"cmd", "reset"}, {"token", tok}}.dump(), "no fault");

  // Same connection, still answering; the cell untouched.
  const auto st = c.request({{"cmd", "status"}});
  ASSERT_TRUE(st);
  EXPECT_TRUE((*st)["ok"].get<bool>());
  EXPECT_EQ((*st)["result"]["state"], "idle");
  EXPECT_TRUE((*st)["result"]["job"].is_null());
  EXPECT_TRUE(query(cfg.db, "SELECT id FROM jobs").empty());
  const auto h = c.request({{"cmd", "history"}});
  ASSERT_TRUE(h);
  EXPECT_TRUE((*h)["result"]["jobs"].empty());

  // An emergency stop with the token latches a fault; reset clears it.
  auto r = c.request({{"cmd", "estop"}, {"token", tok}});
  ASSERT_TRUE(r && (*r)["ok"].get<bool>());
  auto s = wait_status(c, [](const json& x) { return x["state"] == "fault"; }, 10s);
  ASSERT_TRUE(s);
  EXPECT_EQ((*s)["fault"]["code"], "estop");
  expect_error(json{{"cmd", "job.start"}, {"count", 2}, {"seed", 1}, {"token", tok}}.dump(), "fault");
  r = test::request_when_ready(c, {{"cmd", "reset"}, {"token", tok}}, 10s);
  ASSERT_TRUE(r && (*r)["ok"].get<bool>()) << r->dump();
  s = wait_status(c, [](const json& x) { return x["state"] == "idle"; }, 10s);
  ASSERT_TRUE(s);
  EXPECT_EQ(query(cfg.db, "SELECT code FROM faults WHERE cleared_at IS NOT NULL").size(), 1U);
}

TEST(DaemonIntegration, AModelThatWouldNotFinishIsHandedToThePlannerWithTheReasonShown) {
  // The PPO-only model parks G by the plates (it finishes 1 job in 1000 in the simulator): the
  // start lookahead predicts its timeout, so the planner takes the job from its first step; status
  // names the fallback while the job runs, the record keeps it as an event, and the job is done.
  TempDir dir;
  DaemonConfig cfg = test_config(dir);
  cfg.model = std::string(HBEAM_MODELS_DIR) + "/rmappo_ppo.hbm";
  RunningDaemon d(cfg);
  LineClient c;
  ASSERT_TRUE(c.connect(d->status_port()));
  auto r = test::request_when_ready(c, {{"cmd", "job.start"}, {"count", 6}, {"seed", 7}, {"token", d->token()}}, 20s);
  ASSERT_TRUE(r && (*r)["ok"].get<bool>()) << (r ? r->dump() : "no reply");
  auto s = wait_status(
      c, [](const json& x) { return x.contains("controller_fallback") || idle_with_done_job(x); }, 30s);
  ASSERT_TRUE(s);
  ASSERT_TRUE(s->contains("controller_fallback")) << "no fallback shown: " << s->dump();
  EXPECT_EQ((*s)["controller"], "planner");
  EXPECT_NE((*s)["controller_fallback"].get<std::string>().find("lookahead predicts a timeout"), std::string::npos)
      << (*s)["controller_fallback"];
  s = wait_status(c, idle_with_done_job, 90s);
  ASSERT_TRUE(s && idle_with_done_job(*s)) << (s ? s->dump() : "");
  EXPECT_EQ((*s)["last_job"]["status"], "done");
  EXPECT_EQ((*s)["controller"], "rmappo") << "the next job starts with the configured model again";
  EXPECT_EQ(d.stop(), 0);
  const auto ev = query(cfg.db, "SELECT detail FROM events WHERE kind='controller.fallback'");
  ASSERT_EQ(ev.size(), 1U);
  EXPECT_NE(ev[0][0].find("lookahead predicts a timeout"), std::string::npos) << ev[0][0];
}

TEST(DaemonIntegration, ACellThatMakesNoProgressIsHandedToThePlannerByThePaceSupervision) {
  // Without the lookahead (configured off) nothing predicts that the PPO-only model parks G by the
  // plates: the pace supervision alone must see that no plate starts or ends, hand the job to the
  // planner within its limit, show why in status and the record, and the planner finishes the job.
  TempDir dir;
  DaemonConfig cfg = test_config(dir);
  cfg.model = std::string(HBEAM_MODELS_DIR) + "/rmappo_ppo.hbm";
  cfg.lookahead = false;
  RunningDaemon d(cfg);
  LineClient c;
  ASSERT_TRUE(c.connect(d->status_port()));
  auto r = test::request_when_ready(c, {{"cmd", "job.start"}, {"count", 4}, {"seed", 3}, {"token", d->token()}}, 20s);
  ASSERT_TRUE(r && (*r)["ok"].get<bool>()) << (r ? r->dump() : "no reply");
  EXPECT_EQ((*r)["result"]["controller"], "rmappo");
  auto s = wait_status(
      c, [](const json& x) { return x.contains("controller_fallback") || idle_with_done_job(x); }, 30s);
  ASSERT_TRUE(s);
  ASSERT_TRUE(s->contains("controller_fallback")) << "no fallback shown: " << s->dump();
  EXPECT_EQ((*s)["controller"], "planner");
  const std::string reason = (*s)["controller_fallback"].get<std::string>();
  EXPECT_NE(reason.find("no plate started or done for"), std::string::npos) << reason;
  ASSERT_TRUE((*s)["job"].is_object());
  EXPECT_EQ((*s)["job"]["predicted_steps"], 0) << "nothing predicted with the lookahead off";
  s = wait_status(c, idle_with_done_job, 90s);
  ASSERT_TRUE(s && idle_with_done_job(*s)) << (s ? s->dump() : "");
  EXPECT_EQ((*s)["last_job"]["status"], "done");
  EXPECT_EQ((*s)["last_job"]["controller"], "planner");
  EXPECT_TRUE((*s)["last_job"]["predicted_error_pct"].is_null());
  EXPECT_EQ(d.stop(), 0);
  const auto ev = query(cfg.db, "SELECT detail FROM events WHERE kind='controller.fallback'");
  ASSERT_EQ(ev.size(), 1U);
  EXPECT_NE(ev[0][0].find("no plate started or done for 401 steps"), std::string::npos) << ev[0][0];
  EXPECT_NE(ev[0][0].find("\"from\":\"rmappo\""), std::string::npos) << ev[0][0];
  // Handed over within the limit: the record's step, not the status polled some ticks later.
  EXPECT_LE(json::parse(ev[0][0])["step"].get<int>(), ProgressSupervisor::kStallLimit + 2) << ev[0][0];
  const auto plates = query(cfg.db, "SELECT COUNT(*) FROM plates WHERE status='done'");
  ASSERT_EQ(plates.size(), 1U);
  EXPECT_EQ(plates[0][0], "4");
}

TEST(DaemonIntegration, AJobStartedTheMomentTheLastEndsCountsOnlyItsOwnSteps) {
  // The fixed policy predicts in well under a step, so a job started within a step of the last
  // one's end began its plan before any idle step: it counted the stations' clock from the last
  // job's base (631 steps at once), and the stall supervision handed it to the planner at once.
  TempDir dir;
  DaemonConfig cfg = test_config(dir);
  cfg.controller = "fixed";
  RunningDaemon d(cfg);
  LineClient c;
  ASSERT_TRUE(c.connect(d->status_port()));
  auto start = [&](int seed) {
    return json{{"cmd", "job.start"}, {"count", 1}, {"seed", seed}, {"token", d->token()}};
  };
  auto r = test::request_when_ready(c, start(1), 20s);
  ASSERT_TRUE(r && (*r)["ok"].get<bool>()) << (r ? r->dump() : "no reply");
  constexpr int kJobs = 8;
  int started = 1;
  const auto deadline = std::chrono::steady_clock::now() + 60s;
  while (started < kJobs && std::chrono::steady_clock::now() < deadline) {
    // Asked again and again while the last runs: accepted within a millisecond of its end.
    r = c.request(start(started + 1), 2s);
    if (r && (*r)["ok"].get<bool>())
      ++started;
    else
      std::this_thread::sleep_for(1ms);
  }
  ASSERT_EQ(started, kJobs);
  ASSERT_TRUE(wait_status(c, idle_with_done_job, 60s));
  EXPECT_EQ(d.stop(), 0);
  const auto jobs = query(cfg.db, "SELECT id, status, makespan_steps, predicted_steps FROM jobs ORDER BY id");
  ASSERT_EQ(jobs.size(), static_cast<std::size_t>(kJobs));
  for (const auto& j : jobs) {
    EXPECT_EQ(j[1], "done") << "job " << j[0];
    // The bug counted the last job's 631 steps at once; a loaded machine loses a few steps of its own.
    const int predicted = std::stoi(j[3]);
    EXPECT_LE(std::stoi(j[2]), predicted + predicted / 5 + 10) << "job " << j[0] << " counted steps that were not its own";
  }
  EXPECT_TRUE(query(cfg.db, "SELECT id FROM events WHERE kind='controller.fallback'").empty());
}

TEST(DaemonIntegration, RestartResumesFromTheRecordWithoutRedoingAPlate) {
  TempDir dir;
  const DaemonConfig cfg = test_config(dir);
  constexpr std::size_t kPlates = 8;
  std::vector<std::vector<std::string>> done_before;
  {
    RunningDaemon d(cfg);
    LineClient c;
    ASSERT_TRUE(c.connect(d->status_port()));
    auto r = test::request_when_ready(c, {{"cmd", "job.start"}, {"count", kPlates}, {"seed", 3}, {"token", d->token()}}, 20s);
    ASSERT_TRUE(r && (*r)["ok"].get<bool>()) << (r ? r->dump() : "no reply");
    auto s = wait_status(
        c, [](const json& x) { return x["job"].is_object() && x["job"]["plates_done"].get<int>() >= 3; }, 90s);
    ASSERT_TRUE(s && (*s)["job"].is_object()) << (s ? s->dump() : "");
    EXPECT_EQ(d.stop(), 0);  // as on SIGTERM, mid-job
    done_before = query(cfg.db, "SELECT idx, done_at FROM plates WHERE status='done' ORDER BY idx");
    ASSERT_GE(done_before.size(), 3U);
    ASSERT_LT(done_before.size(), kPlates);
    EXPECT_EQ(query(cfg.db, "SELECT status FROM jobs")[0][0], "running");
  }
  {
    RunningDaemon d(cfg);
    LineClient c;
    ASSERT_TRUE(c.connect(d->status_port()));
    // The restart comes up paused, every station held, until an operator resumes.
    auto s = wait_status(
        c,
        [](const json& x) {
          if (x["state"] != "paused") return false;
          for (const auto& rb : x["robots"])
            if (rb["link"] != "up" || rb["state"] != "SAFE") return false;
          return true;
        },
        20s);
    ASSERT_TRUE(s && (*s)["state"] == "paused") << (s ? s->dump() : "");
    std::this_thread::sleep_for(300ms);
    const auto still = c.request({{"cmd", "status"}});
    ASSERT_TRUE(still);
    for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
      EXPECT_EQ((*still)["result"]["robots"][i]["y"], (*s)["robots"][i]["y"]) << "robot " << i << " moved";
      EXPECT_EQ((*still)["result"]["robots"][i]["state"], "SAFE") << i;
    }
    EXPECT_EQ((*still)["result"]["job"]["plates_done"], (*s)["job"]["plates_done"]);
    ASSERT_TRUE(test::resume_when_ready(c, d->token(), 20s));
    s = wait_status(c, idle_with_done_job, 90s);
    ASSERT_TRUE(s);
    ASSERT_TRUE(idle_with_done_job(*s)) << s->dump();
    EXPECT_EQ((*s)["last_job"]["status"], "done");
    EXPECT_EQ(d.stop(), 0);
  }
  // Every plate done once; the plates done before the restart kept their completion.
  EXPECT_EQ(query(cfg.db, "SELECT idx FROM plates WHERE status='done'").size(), kPlates);
  const auto done = count_events(cfg.db, "plate.done");
  ASSERT_EQ(done.size(), kPlates);
  for (const auto& [plate, n] : done) EXPECT_EQ(n, 1) << "plate " << plate;
  for (const auto& row : done_before) {
    const auto now = query(cfg.db, "SELECT done_at FROM plates WHERE idx=" + row[0]);
    EXPECT_EQ(now[0][0], row[1]) << "plate " << row[0];
    // Never started again after it was done.
    const auto later = query(cfg.db, "SELECT e.id FROM events e, events d WHERE e.kind='plate.start' AND "
                                     "d.kind='plate.done' AND e.plate=" + row[0] + " AND d.plate=" + row[0] +
                                     " AND e.id > d.id");
    EXPECT_TRUE(later.empty()) << "plate " << row[0];
  }
  EXPECT_EQ(query(cfg.db, "SELECT id FROM events WHERE kind='job.resume'").size(), 1U);
  EXPECT_EQ(query(cfg.db, "SELECT status FROM jobs")[0][0], "done");
}

}  // namespace
}  // namespace hbeam::daemon
