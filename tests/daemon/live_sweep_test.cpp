// The live cell through hbeamd with its emulated stations, job after job: 1 to 16 plates, the jobs
// that stalled live before the plan-following cycle (issue 13), and plates within 0.3 m of a
// welder's track end with another plate beyond it. Every job must be done, every plate welded once,
// no fault and no stall, and the live makespan must keep the daemon's own prediction (the simulator).

#include "hbeam/daemon/daemon.hpp"  // first: Asio headers

#include <gtest/gtest.h>

#include <cstdint>
#include <cstdio>
#include <string>
#include <vector>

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

/// One job as job.start takes it, and what to call it in a failure.
struct SweepJob {
  json request;
  std::string name;
};

std::vector<SweepJob> sweep_jobs() {
  std::vector<SweepJob> jobs;
  auto counted = [&](int plates, int seed) {
    jobs.push_back({{{"count", plates}, {"seed", seed}},
                    std::to_string(plates) + " plates, seed " + std::to_string(seed)});
  };
  auto listed = [&](const std::string& name, const json& plates) { jobs.push_back({{{"plates", plates}}, name}); };
  // Plates near the track ends with another beyond them, on both beams and at both ends: the snap
  // would bring two mates under d_safe unless the shield moves one aside first.
  listed("right beam 6.98 with 7.55 beyond", json::array({{{"side", 1}, {"y", 6.98}}, {{"side", 1}, {"y", 7.55}}}));
  listed("both beams near the high end",
         json::array({{{"side", 1}, {"y", 6.75}}, {{"side", 1}, {"y", 7.9}}, {{"side", 0}, {"y", 6.9}},
                      {{"side", 0}, {"y", 7.3}}}));
  listed("both beams near the low end",
         json::array({{{"side", 0}, {"y", 1.05}}, {{"side", 0}, {"y", 0.2}}, {{"side", 1}, {"y", 1.2}},
                      {{"side", 1}, {"y", 0.75}}}));
  listed("both ends of both beams",
         json::array({{{"side", 1}, {"y", 6.98}}, {{"side", 1}, {"y", 7.55}}, {{"side", 0}, {"y", 6.72}},
                      {{"side", 0}, {"y", 7.95}}, {{"side", 1}, {"y", 1.1}}, {{"side", 1}, {"y", 0.3}},
                      {{"side", 0}, {"y", 3.0}}, {{"side", 1}, {"y", 4.0}}}));
#ifdef HBEAM_SANITIZED
  // Five times slower under a sanitizer: the short and the long end of the sweep, one job that stalled.
  for (int plates : {1, 8, 16}) counted(plates, 100 + plates);
  counted(8, 7);
#else
  // The jobs that stalled live (issue 13), then the sweep.
  counted(8, 7);
  counted(8, 8);
  counted(9, 8);
  counted(10, 9);
  for (int plates = 1; plates <= 16; ++plates) counted(plates, 100 + plates);
#endif
  return jobs;
}

TEST(LiveSweep, EveryJobOfOneToSixteenPlatesIsDoneLiveAtTheSimulatorsPace) {
  TempDir dir;
  DaemonConfig cfg = test::emulated_config(dir, test::test_time_scale(25.0));
  cfg.model = std::string(HBEAM_MODELS_DIR) + "/rmappo.hbm";
  // As on the cell's PC: the loop SCHED_FIFO, so that the other tests ctest runs beside this one
  // do not delay its steps (CI runs as root; elsewhere the kernel may refuse, see below).
  cfg.realtime_priority = 20;
  // The record's commits run on the loop's thread: with the rest of the suite writing its own
  // records beside this test, an fsync may outlast a step. This test is about the pace.
  cfg.db_full_sync = false;
  test::RunningDaemon d(cfg);
  LineClient c;
  ASSERT_TRUE(c.connect(d->status_port()));
  auto metric = [&c](const char* name) {
    const auto m = c.request({{"cmd", "metrics"}});
    return m && (*m)["ok"].get<bool>() ? (*m)["result"][name].get<std::int64_t>() : std::int64_t{-1};
  };
  const bool realtime = metric("loop_realtime_priority") == 20;
  // Measured: 0-3 steps over the prediction on a quiet machine, 0-7 under SCHED_FIFO beside two
  // compilers or the rest of the suite (a pause of the whole VM still trips the stations' 12 ms
  // watchdogs now and then). The failures of before were +4% to +9% and stalls. At normal priority
  // under load a late tick costs a step now and then: only stalls are caught then.
  // A job in which the whole machine paused gets the loose bound too, and is named: the stations'
  // watchdogs tripped (the loop was silent 300 ms of station time, 12 ms of wall time) or the loop
  // lost whole periods (a station's own stall no longer trips its watchdog).
  const auto allowed = [realtime](int predicted, bool tripped) {
    return realtime && !tripped ? predicted + 5 + predicted * 3 / 200 : predicted + 10 + predicted / 10;
  };
  if (!realtime) std::printf("note: the kernel refused SCHED_FIFO; the pace bound is the loose one\n");
  const std::vector<SweepJob> jobs = sweep_jobs();
  for (const SweepJob& job : jobs) {
    json req = job.request;
    req["cmd"] = "job.start";
    req["token"] = d->token();
    const std::int64_t trips_before = metric("watchdog_recoveries");
    const std::int64_t late_before = metric("late_periods");
    const auto r = test::request_when_ready(c, req, 20s);
    ASSERT_TRUE(r && (*r)["ok"].get<bool>()) << job.name << ": " << (r ? r->dump() : "no reply");
    const std::int64_t id = (*r)["result"]["job"].get<std::int64_t>();
    // A 16-plate job is about 1,100 steps: 45 s of wall time at time scale 25 would be 2.5 times that.
    const auto s = wait_status(
        c, [&](const json& x) { return x["job"].is_null() && x["last_job"].is_object() && x["last_job"]["id"] == id; },
        std::chrono::seconds(static_cast<int>(120 * test::kSanitizerSlowdown)));
    ASSERT_TRUE(s) << job.name << ": no status";
    ASSERT_EQ((*s)["state"], "idle") << job.name << ": " << s->dump();
    const json& last = (*s)["last_job"];
    EXPECT_EQ(last["status"], "done") << job.name << ": " << last.dump();
    const int makespan = last["makespan_steps"].get<int>();
    const int predicted = last["predicted_steps"].get<int>();
    const int lb = last["lb_steps"].get<int>();
    EXPECT_GE(makespan, lb) << job.name;
    // The plan is the simulator and the stations follow it: the live makespan is the prediction's.
    const bool tripped = metric("watchdog_recoveries") != trips_before || metric("late_periods") != late_before;
    if (tripped) std::printf("note: %s: the machine paused (a watchdog or a late tick); the loose bound\n", job.name.c_str());
    EXPECT_LE(makespan, allowed(predicted, tripped)) << job.name << ": predicted " << predicted << ", LB " << lb;
    const std::string where = " WHERE job_id=" + std::to_string(id);
    const auto done = query(cfg.db, "SELECT COUNT(*) FROM plates" + where + " AND status='done'");
    const auto all = query(cfg.db, "SELECT COUNT(*) FROM plates" + where);
    ASSERT_EQ(done.size(), 1U);
    EXPECT_EQ(done[0][0], all[0][0]) << job.name << ": not every plate done";
    EXPECT_EQ(query(cfg.db, "SELECT COUNT(*) FROM events" + where + " AND kind='plate.done'")[0][0], all[0][0])
        << job.name << ": a plate done twice or not at all";
    // A model that fails a job in the simulator is handed to the planner by the start prediction;
    // the pace supervision must never have had to.
    for (const auto& ev : query(cfg.db, "SELECT detail FROM events" + where + " AND kind='controller.fallback'"))
      EXPECT_EQ(ev[0].find("no plate started or done"), std::string::npos) << job.name << ": stalled: " << ev[0];
  }
  EXPECT_TRUE(query(cfg.db, "SELECT code, message FROM faults").empty());
  EXPECT_EQ(d.stop(), 0);
}

}  // namespace
}  // namespace hbeam::daemon
