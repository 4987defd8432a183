// Crash safety (issue 8): hbeamd (--emulate, high time scale) is killed with SIGKILL at pseudo-random
// points of one job, at least kKills times, and started again each time on the same record and token
// file. At the end the record must show the job done and every plate done exactly once. Prints one
// `RELIABILITY {json}` line for scripts/reliability_report.sh.

#include "hbeam/station/detail/asio.hpp"  // first: see there

#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <fstream>
#include <map>
#include <random>
#include <regex>
#include <sstream>

#include "hbeamd_process.hpp"
#include "test_support.hpp"

namespace hbeam::daemon {
namespace {

using nlohmann::json;
using test::LineClient;
using test::query;
using test::TempDir;
using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;

constexpr int kKills = 20;       // SIGKILLs that must land while the job is unfinished
constexpr int kMaxKills = 40;    // bound on the loop
constexpr int kPlates = 12;
constexpr auto kTotalBudget = 55s;

using Process = test::HbeamdProcess;

std::vector<std::string> args_for(const TempDir& dir) {
  return {"--emulate", "--time-scale", std::to_string(test::test_time_scale(25.0)), "--status-port", "0", "--twin-port", "0", "--web-port", "0",
          "--db", dir.file("record.db"), "--token-file", dir.file("token")};
}

std::string read_token(const TempDir& dir) {
  std::ifstream in(dir.file("token"));
  std::string t;
  std::getline(in, t);
  return t;
}

std::size_t plates_done(const std::string& db) {
  return query(db, "SELECT idx FROM plates WHERE status='done'").size();
}

std::string job_status(const std::string& db) {
  const auto rows = query(db, "SELECT status FROM jobs");
  return rows.empty() ? "" : rows[0][0];
}

TEST(CrashLoop, SigkillAtRandomPointsOfOneJobLosesNothingAndDoublesNothing) {
  const auto t0 = Clock::now();
  TempDir dir;
  const std::string db = dir.file("record.db");
  {
    Process p(args_for(dir), dir.file("log0"));
    const auto port = p.status_port(20s);
    ASSERT_TRUE(port) << p.log();
    LineClient c;
    ASSERT_TRUE(c.connect(*port));
    const auto r = test::request_when_ready(c, {{"cmd", "job.start"}, {"count", kPlates}, {"seed", 8}, {"token", read_token(dir)}}, 20s);
    ASSERT_TRUE(r && (*r)["ok"].get<bool>()) << (r ? r->dump() : "no reply");
    // The first kill lands somewhere in the job's first moments (pseudo-random below).
  }
  // The scope above killed the first process right after job.start: that is kill 1.
  int kills = 1;
  int kills_mid_job = job_status(db) == "running" ? 1 : 0;
  std::mt19937 rng(20240611);
  std::uniform_int_distribution<int> wide(5, 350);   // ms after spawn: startup, resume, any plate phase
  std::uniform_int_distribution<int> narrow(5, 90);  // ms after spawn: startup and resume only
  std::vector<int> delays;
  std::vector<std::size_t> done_after;
  while (kills_mid_job < kKills && kills < kMaxKills && Clock::now() - t0 < kTotalBudget - 20s) {
    ASSERT_EQ(job_status(db), "running") << "the job finished before " << kKills << " kills landed in it";
    // Near the end of the job, kill early so that the remaining kills still land inside it.
    const std::size_t left = static_cast<std::size_t>(kPlates) - plates_done(db);
    const int delay = left <= 2 ? narrow(rng) : wide(rng);
    Process p(args_for(dir), dir.file("log" + std::to_string(kills)));
    // The restarted cell waits, paused, for the operator: resumed as soon as it can be, then killed
    // delay ms after the spawn (at once when the resume took longer).
    const auto spawned = Clock::now();
    if (const auto port = p.status_port(10s)) {
      LineClient c;
      if (c.connect(*port)) (void)test::resume_when_ready(c, read_token(dir), 5s);
    }
    std::this_thread::sleep_until(spawned + std::chrono::milliseconds(delay));
    p.signal(SIGKILL);
    const auto code = p.wait_exit(10s);
    ASSERT_TRUE(code) << "hbeamd did not die";
    ++kills;
    delays.push_back(delay);
    done_after.push_back(plates_done(db));
    if (job_status(db) == "running") ++kills_mid_job;
  }
  ASSERT_GE(kills_mid_job, kKills) << "only " << kills_mid_job << " kills landed in the job";

  // The last restart runs the job to its end.
  Process p(args_for(dir), dir.file("log-final"));
  const auto port = p.status_port(20s);
  ASSERT_TRUE(port) << p.log();
  {
    LineClient c;
    ASSERT_TRUE(c.connect(*port));
    ASSERT_TRUE(test::resume_when_ready(c, read_token(dir), 20s)) << p.log();
  }
  const auto end = Clock::now() + 30s;
  while (job_status(db) != "done" && Clock::now() < end) std::this_thread::sleep_for(20ms);
  ASSERT_EQ(job_status(db), "done") << p.log();
  p.signal(SIGTERM);
  const auto code = p.wait_exit(20s);
  ASSERT_TRUE(code);
  EXPECT_EQ(*code, 0) << p.log();

  // The record: one job, done; every plate done exactly once, none started again after it was done.
  EXPECT_EQ(query(db, "SELECT id FROM jobs").size(), 1U);
  EXPECT_EQ(plates_done(db), static_cast<std::size_t>(kPlates));
  EXPECT_TRUE(query(db, "SELECT idx FROM plates WHERE done_at IS NULL OR done_step < started_step").empty());
  std::map<std::string, int> done_events;
  for (const auto& row : query(db, "SELECT plate FROM events WHERE kind='plate.done'")) ++done_events[row[0]];
  int duplicated = 0;
  for (const auto& [plate, n] : done_events) {
    EXPECT_EQ(n, 1) << "plate " << plate << " has " << n << " completion events";
    if (n > 1) ++duplicated;
  }
  // A plate's completion and its event are one transaction: no kill can leave one without the other.
  const int missing_events = kPlates - static_cast<int>(done_events.size());
  EXPECT_EQ(missing_events, 0);
  EXPECT_TRUE(query(db, "SELECT e.plate FROM events e, events d WHERE e.kind='plate.start' AND "
                        "d.kind='plate.done' AND e.plate=d.plate AND e.id > d.id")
                  .empty())
      << "a plate was started again after it was done";
  const auto resumes = query(db, "SELECT id FROM events WHERE kind='job.resume'").size();
  const double total_s = std::chrono::duration<double>(Clock::now() - t0).count();
  json line = {{"scenario", "crash_loop"},
               {"injects", "SIGKILL of hbeamd at pseudo-random points of one job, restarted on the same db and token"},
               {"outcome", "job resumed from the record after every restart and finished; no plate done twice"},
               {"kills_survived", kills},
               {"kills_mid_job", kills_mid_job},
               {"resumes", resumes},
               {"plates", kPlates},
               {"duplicate_completions", duplicated},
               {"plates_without_done_event", missing_events},
               {"kill_delays_ms", delays},
               {"plates_done_after_kill", done_after},
               {"total_s", total_s}};
  std::printf("RELIABILITY %s\n", line.dump().c_str());
  std::fflush(stdout);
  EXPECT_LT(total_s, 60.0);
}

}  // namespace
}  // namespace hbeam::daemon
