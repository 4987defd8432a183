// The hbeamd program itself: SIGTERM shuts it down cleanly (exit 0, stations left SAFE, record
// closed); SIGKILL mid-job and a restart resume the job from the record.

#include "hbeam/station/detail/asio.hpp"  // first: see there

#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fstream>
#include <map>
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
using test::wait_status;
using namespace std::chrono_literals;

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

TEST(HbeamdProcess, SigtermShutsDownCleanly) {
  TempDir dir;
  Process p(args_for(dir), dir.file("log"));
  const auto port = p.status_port(20s);
  ASSERT_TRUE(port) << p.log();
  LineClient c;
  ASSERT_TRUE(c.connect(*port));
  ASSERT_TRUE(wait_status(c, [](const json& s) { return s["robots"][0]["state"] == "OPERATIONAL"; }, 20s));
  auto refused = c.request({{"cmd", "job.pause"}, {"token", "not-the-token"}});
  ASSERT_TRUE(refused && !(*refused)["ok"].get<bool>());
  auto r = test::request_when_ready(c, {{"cmd", "job.start"}, {"count", 4}, {"seed", 2}, {"token", read_token(dir)}}, 20s);
  ASSERT_TRUE(r && (*r)["ok"].get<bool>());
  p.signal(SIGTERM);
  const auto code = p.wait_exit(20s);
  ASSERT_TRUE(code) << p.log();
  EXPECT_EQ(*code, 0) << p.log();
  EXPECT_NE(p.log().find("hbeamd: stopped"), std::string::npos);
  // Every cell-changing command is logged with its peer, refusals too.
  EXPECT_NE(p.log().find("control: job.pause from 127.0.0.1:"), std::string::npos) << p.log();
  EXPECT_NE(p.log().find("refused: missing or wrong token"), std::string::npos) << p.log();
  EXPECT_NE(p.log().find("control: job.start from 127.0.0.1:"), std::string::npos) << p.log();
  // The record is readable and the job is still there to resume.
  EXPECT_EQ(query(dir.file("record.db"), "SELECT status FROM jobs")[0][0], "running");
}

TEST(HbeamdProcess, SigkillMidJobThenRestartResumesFromTheRecord) {
  TempDir dir;
  constexpr int kPlates = 8;
  std::size_t done_at_kill = 0;
  {
    Process p(args_for(dir), dir.file("log1"));
    const auto port = p.status_port(20s);
    ASSERT_TRUE(port) << p.log();
    LineClient c;
    ASSERT_TRUE(c.connect(*port));
    auto r = test::request_when_ready(c, {{"cmd", "job.start"}, {"count", kPlates}, {"seed", 11}, {"token", read_token(dir)}}, 20s);
    ASSERT_TRUE(r && (*r)["ok"].get<bool>()) << (r ? r->dump() : "");
    auto s = wait_status(
        c, [](const json& x) { return x["job"].is_object() && x["job"]["plates_done"].get<int>() >= 2; }, 90s);
    ASSERT_TRUE(s && (*s)["job"].is_object());
    p.signal(SIGKILL);
    const auto code = p.wait_exit(10s);
    ASSERT_TRUE(code);
    EXPECT_EQ(*code, 128 + SIGKILL);
    done_at_kill = query(dir.file("record.db"), "SELECT idx FROM plates WHERE status='done'").size();
    EXPECT_GE(done_at_kill, 2U);
  }
  Process p(args_for(dir), dir.file("log2"));
  const auto port = p.status_port(20s);
  ASSERT_TRUE(port) << p.log();
  LineClient c;
  ASSERT_TRUE(c.connect(*port));
  // No motion until an operator resumes the job the kill interrupted.
  auto paused = wait_status(c, [](const json& x) { return x["state"] == "paused"; }, 20s);
  ASSERT_TRUE(paused && (*paused)["state"] == "paused") << p.log();
  ASSERT_TRUE(test::resume_when_ready(c, read_token(dir), 20s)) << p.log();
  auto s = wait_status(c, [](const json& x) { return x["state"] == "idle" && x["last_job"].is_object(); }, 90s);
  ASSERT_TRUE(s && (*s)["last_job"].is_object()) << p.log();
  EXPECT_EQ((*s)["last_job"]["status"], "done");
  p.signal(SIGTERM);
  ASSERT_TRUE(p.wait_exit(20s));
  const std::string db = dir.file("record.db");
  EXPECT_EQ(query(db, "SELECT idx FROM plates WHERE status='done'").size(), static_cast<std::size_t>(kPlates));
  std::map<std::string, int> done;
  for (const auto& row : query(db, "SELECT plate FROM events WHERE kind='plate.done'")) ++done[row[0]];
  EXPECT_EQ(done.size(), static_cast<std::size_t>(kPlates));
  for (const auto& [plate, n] : done) EXPECT_EQ(n, 1) << "plate " << plate;
  EXPECT_NE(p.log().find("found unfinished in the record"), std::string::npos);
}

}  // namespace
}  // namespace hbeam::daemon
