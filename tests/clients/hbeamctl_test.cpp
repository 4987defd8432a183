// hbeamctl as a process against a test daemon (in-process, emulated stations, ephemeral ports):
// status --json parses, job start --wait runs a job to its end, error replies and an unreachable
// daemon give non-zero exits with the error on stderr.

#include "hbeam/daemon/daemon.hpp"  // first: Asio headers

#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fstream>
#include <memory>
#include <sstream>
#include <thread>

#include "hbeam/daemon/production_record.hpp"
#include "test_support.hpp"

namespace hbeam::daemon {
namespace {

using nlohmann::json;
using test::TempDir;
using namespace std::chrono_literals;

struct CtlRun {
  int code = -1;  // exit code, 128 + signal, or -1 when it did not end in time (killed)
  std::string out;
  std::string err;
};

std::string slurp(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

/// Runs hbeamctl with args; killed past the deadline.
CtlRun hbeamctl(const TempDir& dir, const std::vector<std::string>& args, std::chrono::seconds deadline = 60s) {
  const std::string out = dir.file("out"), err = dir.file("err");
  // Everything the child needs is made before fork: the daemon's threads may hold the allocator's lock.
  std::vector<std::string> copy = args;
  std::string exe = HBEAMCTL_PATH;
  std::vector<char*> argv{exe.data()};
  for (auto& a : copy) argv.push_back(a.data());
  argv.push_back(nullptr);
  const pid_t pid = ::fork();
  if (pid == 0) {
    const int o = ::open(out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
    const int e = ::open(err.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
    if (o < 0 || e < 0 || ::dup2(o, 1) < 0 || ::dup2(e, 2) < 0) ::_exit(126);
    ::execv(exe.c_str(), argv.data());
    ::_exit(127);
  }
  CtlRun r;
  const auto end = std::chrono::steady_clock::now() + deadline;
  int status = 0;
  for (;;) {
    const pid_t w = ::waitpid(pid, &status, WNOHANG);
    if (w == pid) {
      r.code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
      break;
    }
    if (std::chrono::steady_clock::now() > end) {
      ::kill(pid, SIGKILL);
      (void)::waitpid(pid, &status, 0);
      break;
    }
    std::this_thread::sleep_for(10ms);
  }
  r.out = slurp(out);
  r.err = slurp(err);
  return r;
}

class HbeamctlTest : public ::testing::Test {
 protected:
  void SetUp() override {
    DaemonConfig c;
    c.emulate = true;
    c.time_scale = 50.0;
    c.status_port = 0;
    c.twin_port = 0;
    c.web_port = 0;
    c.db = dir_.file("record.db");
    c.token_file = dir_.file("token");
    daemon_ = std::make_unique<Daemon>(c, false);
    thread_ = std::thread([this] { exit_code_ = daemon_->run(); });
  }
  void TearDown() override {
    daemon_->request_stop();
    thread_.join();
    EXPECT_EQ(exit_code_, 0);
    daemon_.reset();
  }
  /// The common flags: this daemon's port and token file.
  std::vector<std::string> with(std::vector<std::string> args) const {
    std::vector<std::string> v = {"--port", std::to_string(daemon_->status_port()), "--token-file",
                                  dir_.file("token"), "--timeout", "10"};
    for (auto& a : args) v.push_back(std::move(a));
    return v;
  }

  TempDir dir_;
  std::unique_ptr<Daemon> daemon_;
  std::thread thread_;
  int exit_code_ = -1;
};

TEST_F(HbeamctlTest, StatusJsonParses) {
  const CtlRun r = hbeamctl(dir_, with({"status", "--json"}));
  ASSERT_EQ(r.code, 0) << r.err;
  const json j = json::parse(r.out, nullptr, false);
  ASSERT_FALSE(j.is_discarded()) << r.out;
  EXPECT_TRUE(j["ok"].get<bool>());
  EXPECT_EQ(j["result"]["robots"].size(), 5U);
  const CtlRun table = hbeamctl(dir_, with({"status"}));
  ASSERT_EQ(table.code, 0) << table.err;
  EXPECT_NE(table.out.find("cell: idle"), std::string::npos) << table.out;
  EXPECT_NE(table.out.find("W4"), std::string::npos) << table.out;
}

TEST_F(HbeamctlTest, JobStartWaitRunsTheJobToItsEnd) {
  // Wait until the stations are operational, so the job starts at once.
  for (int i = 0; i < 200; ++i) {
    const CtlRun s = hbeamctl(dir_, with({"status", "--json"}));
    const json j = json::parse(s.out, nullptr, false);
    if (!j.is_discarded() && j["result"]["robots"][4]["state"] == "OPERATIONAL") break;
    std::this_thread::sleep_for(50ms);
  }
  const CtlRun r = hbeamctl(dir_, with({"job", "start", "--plates", "3", "--seed", "4", "--wait"}), 90s);
  ASSERT_EQ(r.code, 0) << r.out << r.err;
  EXPECT_NE(r.out.find("makespan"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("LB"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("job 1 done: 3 plates"), std::string::npos) << r.out;
  const CtlRun h = hbeamctl(dir_, with({"history", "--json"}));
  ASSERT_EQ(h.code, 0) << h.err;
  const json j = json::parse(h.out, nullptr, false);
  ASSERT_FALSE(j.is_discarded());
  ASSERT_EQ(j["result"]["jobs"].size(), 1U);
  EXPECT_EQ(j["result"]["jobs"][0]["status"], "done");
  EXPECT_EQ(j["result"]["jobs"][0]["plates_done"], 3);
}

TEST_F(HbeamctlTest, JobFromAFile) {
  const std::string job = dir_.file("job.json");
  std::ofstream(job) << R"([{"plates": [{"side": 0, "y": 2.5}]}, {"plates": [{"side": 1, "y": 3.5}, {"side": 0, "y": 6.0}]}])";
  const CtlRun r = hbeamctl(dir_, with({"job", "start", "--job", job, "--job-index", "1", "--json"}));
  ASSERT_EQ(r.code, 0) << r.err;
  const json j = json::parse(r.out, nullptr, false);
  ASSERT_FALSE(j.is_discarded()) << r.out;
  EXPECT_EQ(j["result"]["plates"], 2);
  const CtlRun bad = hbeamctl(dir_, with({"job", "start", "--job", job, "--job-index", "2"}));
  EXPECT_EQ(bad.code, 2);
  EXPECT_NE(bad.err.find("out of range"), std::string::npos) << bad.err;
}

TEST_F(HbeamctlTest, HistoryPagesThroughEveryJob) {
  {
    // 250 finished jobs written beside the daemon (WAL: a second writer waits its turn).
    ProductionRecord rec(dir_.file("record.db"), false);
    sim::Job job;
    job.push_back({0, 1.5});
    job.push_back({1, 4.0});
    for (int i = 0; i < 250; ++i) {
      std::int64_t id = 0;
      ASSERT_FALSE(rec.create_job(job, static_cast<std::uint64_t>(i), 100, 101, "planner", id));
      ASSERT_FALSE(rec.finish_job(id, "done", 102));
    }
  }
  auto jobs_of = [](const CtlRun& r) {
    const json j = json::parse(r.out, nullptr, false);
    return j.is_discarded() ? json() : j["result"]["jobs"];
  };
  CtlRun r = hbeamctl(dir_, with({"history", "--all", "--json"}));
  ASSERT_EQ(r.code, 0) << r.err;
  json jobs = jobs_of(r);
  ASSERT_TRUE(jobs.is_array()) << r.out.substr(0, 200);
  ASSERT_EQ(jobs.size(), 250U);  // one document, all of them, newest first
  EXPECT_EQ(jobs[0]["id"], 250);
  EXPECT_EQ(jobs[249]["id"], 1);
  r = hbeamctl(dir_, with({"history", "--limit", "150", "--json"}));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(jobs_of(r).size(), 150U);
  r = hbeamctl(dir_, with({"history", "--json"}));  // the default: the newest 20
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(jobs_of(r).size(), 20U);
  r = hbeamctl(dir_, with({"history", "--all"}));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("planner"), std::string::npos);
}

TEST_F(HbeamctlTest, EstopNeedsNoToken) {
  // No token file at all: a stop button anyone who reaches the daemon may press.
  const CtlRun r = hbeamctl(dir_, {"--port", std::to_string(daemon_->status_port()), "--token-file",
                                   dir_.file("missing.token"), "estop", "guard door open"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("estop: ok"), std::string::npos) << r.out;
  const CtlRun s = hbeamctl(dir_, with({"status", "--json"}));
  const json j = json::parse(s.out, nullptr, false);
  ASSERT_FALSE(j.is_discarded()) << s.out;
  EXPECT_EQ(j["result"]["state"], "fault");
  EXPECT_NE(j["result"]["fault"]["message"].get<std::string>().find("guard door open"), std::string::npos);
}

TEST_F(HbeamctlTest, ErrorsGiveNonZeroExits) {
  // An error reply from the daemon: no fault to reset.
  CtlRun r = hbeamctl(dir_, with({"reset"}));
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("no fault"), std::string::npos) << r.err;
  // A wrong token (estop needs none, pause does).
  const std::string wrong = dir_.file("wrong.token");
  std::ofstream(wrong) << "not-the-token\n";
  r = hbeamctl(dir_, {"--port", std::to_string(daemon_->status_port()), "--token-file", wrong, "job", "pause"});
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("token"), std::string::npos) << r.err;
  // A bad job: the daemon names the plate.
  const std::string job = dir_.file("bad.json");
  std::ofstream(job) << R"({"plates": [{"side": 3, "y": 1.0}]})";
  r = hbeamctl(dir_, with({"job", "start", "--job", job}));
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("bad job"), std::string::npos) << r.err;
  // Usage errors.
  r = hbeamctl(dir_, with({"dance"}));
  EXPECT_EQ(r.code, 2);
  r = hbeamctl(dir_, with({"job", "start"}));
  EXPECT_EQ(r.code, 2);
  r = hbeamctl(dir_, with({"status", "--port", "x"}));
  EXPECT_EQ(r.code, 2);
  // No daemon there: a closed loopback port.
  r = hbeamctl(dir_, {"--port", "1", "--timeout", "2", "status"});
  EXPECT_EQ(r.code, 3);
  EXPECT_NE(r.err.find("cannot connect"), std::string::npos) << r.err;
  // The daemon is unharmed.
  r = hbeamctl(dir_, with({"status", "--json"}));
  EXPECT_EQ(r.code, 0);
}

}  // namespace
}  // namespace hbeam::daemon
