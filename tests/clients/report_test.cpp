// hbeam-report on a tiny budget: a MAPPO model trained for one iteration by the built hbeam-train, then
// the report on two jobs of 6 and 7 plates. Both run as processes under `timeout`, in a temp dir.

#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include "report_data.hpp"
#include "temp_dir.hpp"

namespace hbeam::report {
namespace {

namespace fs = std::filesystem;

/// What a finished child process left.
struct ProcessRun {
  int exit_code = -1;  ///< -1 when it did not exit normally (killed by timeout, say).
  std::string output;  ///< stdout and stderr together.
};

// Runs words under `timeout` with its output in a file of dir; bounded at `seconds`.
ProcessRun run(const testing::TempDir& dir, const std::vector<std::string>& words, int seconds = 90) {
  const fs::path out = dir.path() / "run.out";
  const std::string command =
      "timeout -k 5 " + std::to_string(seconds) + " " + shell_join(words) + " >" + shell_quote(out.string()) + " 2>&1";
  const int status = std::system(command.c_str());
  ProcessRun r;
  if (status != -1 && WIFEXITED(status)) r.exit_code = WEXITSTATUS(status);
  std::ifstream in(out);
  std::stringstream text;
  text << in.rdbuf();
  r.output = text.str();
  return r;
}

std::string read_all(const fs::path& path) {
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

bool is_png(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  char magic[8] = {};
  in.read(magic, sizeof magic);
  return in.gcount() == 8 && std::string(magic, 4) == "\x89PNG" && fs::file_size(path) > 1000;
}

TEST(ReportProgram, WritesTheReportOnATinyBudget) {
  testing::TempDir dir;
  const std::string model = (dir.path() / "m.hbm").string();
  const ProcessRun train = run(dir, {HBEAM_TRAIN_PATH, "--algo", "mappo", "--steps", "3200", "--eval-every", "1",
                              "--eval-jobs", "1", "--out", model, "--quiet"});
  ASSERT_EQ(train.exit_code, 0) << train.output;
  ASSERT_TRUE(fs::exists(model)) << train.output;

  const ProcessRun report = run(dir, {HBEAM_REPORT_PATH, "--model", "mappo=" + model, "--jobs", "2", "--plates", "6-7",
                               "--threads", "2", "--out-dir", dir.path().string()});
  ASSERT_EQ(report.exit_code, 0) << report.output;
  const fs::path md_path = dir.path() / "results.md";
  ASSERT_TRUE(fs::exists(md_path)) << report.output;
  const std::string md = read_all(md_path);

  // The table 3 analogue: LB beside the three schedulers, and each scheduler's row per plate count.
  EXPECT_NE(md.find("| plates | LB | fixed | planner | MAPPO |"), std::string::npos) << md;
  for (const char* plates : {"6", "7"}) {
    for (const char* scheduler : {"fixed", "planner", "MAPPO"}) {
      const std::string row = std::string("| ") + plates + " | " + scheduler + " | ";
      EXPECT_NE(md.find(row), std::string::npos) << row << "\n" << md;
    }
  }
  EXPECT_EQ(md.find("| 8 |"), std::string::npos);
  // The command line and the budget from the run's logs (the JSON summary, or the CSV alone).
  EXPECT_NE(md.find("--jobs 2 --plates 6-7"), std::string::npos);
  EXPECT_NE(md.find("| MAPPO | `" + model + "` | 3200 | 1 |"), std::string::npos) << md;
  EXPECT_NE(md.find("## What matches the paper and what does not"), std::string::npos);
  EXPECT_NE(md.find("(the paper's table 3)"), std::string::npos);

  for (const char* png : {"training_by_group.png", "validation.png", "completion_boxplot.png", "team_reward.png"}) {
    const fs::path path = dir.path() / "results" / png;
    EXPECT_TRUE(fs::exists(path) && is_png(path)) << path;
    EXPECT_NE(md.find(std::string("](results/") + png + ")"), std::string::npos) << png;
  }
  for (const char* dat : {"makespans_6.dat", "makespans_7.dat", "team_reward.dat", "validation_mappo.dat"}) {
    const fs::path path = dir.path() / "results" / dat;
    EXPECT_TRUE(fs::exists(path) && fs::file_size(path) > 0) << path;
  }
}

TEST(ReportProgram, BadArgumentsExit2NamingTheProblem) {
  testing::TempDir dir;
  struct Case {
    std::vector<std::string> args;
    std::string named;
  };
  const std::string missing = (dir.path() / "none.hbm").string();
  const std::string junk = (dir.path() / "junk.hbm").string();
  std::ofstream(junk) << "not a model";
  const Case cases[] = {
      {{"--jobs", "0"}, "--jobs"},
      {{"--model", "foo"}, "--model"},
      {{"--model", "mappo=" + missing}, missing},
      {{"--model", "mappo=" + junk}, junk},
      {{"--plates", "9-6"}, "--plates"},
      {{"--threads", "x"}, "--threads"},
      {{"--seed"}, "--seed"},
      {{"--frobnicate"}, "--frobnicate"},
  };
  for (const auto& c : cases) {
    std::vector<std::string> words = {HBEAM_REPORT_PATH, "--out-dir", dir.path().string()};
    words.insert(words.end(), c.args.begin(), c.args.end());
    const ProcessRun r = run(dir, words, 30);
    EXPECT_EQ(r.exit_code, 2) << shell_join(words) << "\n" << r.output;
    EXPECT_NE(r.output.find(c.named), std::string::npos) << shell_join(words) << "\n" << r.output;
  }
  EXPECT_FALSE(fs::exists(dir.path() / "results.md"));
}

TEST(TrainProgram, BadArgumentsExit2NamingTheProblem) {
  testing::TempDir dir;
  const std::string out = (dir.path() / "m.hbm").string();
  const std::vector<std::pair<std::vector<std::string>, std::string>> cases = {
      {{"--gamma", "0.999"}, "--gamma"},  // above the reward's shaping gamma: stalling could pay
      {{"--gamma", "x"}, "--gamma"},
      {{"--algo", "dqn"}, "--algo"},
      {{"--frobnicate"}, "--frobnicate"},
      {{"--check-reward", "--jobs", "0"}, "--jobs"},
  };
  for (const auto& [args, named] : cases) {
    std::vector<std::string> words = {HBEAM_TRAIN_PATH};
    if (args.front() != "--check-reward") words.insert(words.end(), {"--out", out});
    words.insert(words.end(), args.begin(), args.end());
    const ProcessRun r = run(dir, words, 30);
    EXPECT_EQ(r.exit_code, 2) << shell_join(words) << "\n" << r.output;
    EXPECT_NE(r.output.find(named), std::string::npos) << shell_join(words) << "\n" << r.output;
  }
  EXPECT_FALSE(fs::exists(out));
}

}  // namespace
}  // namespace hbeam::report
