// hbeam-report --live on a tiny set: one 6-plate job, the fixed policy and the planner, each through
// its own hbeamd --emulate child at a high time scale. The table must parse, and its live figures must
// be those of the daemons' own records (opened here after the run), its simulated ones those of the
// simulator on the same job. No timing assertions: a loaded machine may make the live job slower.

#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "hbeam/daemon/production_record.hpp"
#include "hbeam/sim/environment.hpp"
#include "hbeam/sim/fixed_policy.hpp"
#include "hbeam/sim/job_generator.hpp"
#include "hbeam/sim/planner.hpp"
#include "report_data.hpp"
#include "temp_dir.hpp"

namespace hbeam::report {
namespace {

namespace fs = std::filesystem;

std::string read_all(const fs::path& path) {
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

std::vector<std::string> cells_of(const std::string& line) {
  std::vector<std::string> cells;
  std::string cell;
  for (std::size_t i = 1; i < line.size(); ++i) {
    if (line[i] == '|' && line[i - 1] != '\\') {
      while (!cell.empty() && cell.back() == ' ') cell.pop_back();
      while (!cell.empty() && cell.front() == ' ') cell.erase(cell.begin());
      cells.push_back(cell);
      cell.clear();
    } else {
      cell += line[i];
    }
  }
  return cells;
}

// The rows of the markdown table whose header starts with `first`, each keyed by column name.
std::vector<std::map<std::string, std::string>> table(const std::string& md, const std::string& first) {
  std::vector<std::map<std::string, std::string>> rows;
  std::istringstream in(md);
  std::string line;
  std::vector<std::string> header;
  while (std::getline(in, line)) {
    if (header.empty()) {
      if (line.rfind("| " + first + " |", 0) == 0) {
        header = cells_of(line);
        std::getline(in, line);  // |---|
      }
      continue;
    }
    if (line.empty() || line[0] != '|') break;
    const auto cells = cells_of(line);
    EXPECT_EQ(cells.size(), header.size()) << line;
    std::map<std::string, std::string> row;
    for (std::size_t k = 0; k < cells.size() && k < header.size(); ++k) row[header[k]] = cells[k];
    rows.push_back(row);
  }
  return rows;
}

std::string one_decimal(double v) {
  char b[64];
  std::snprintf(b, sizeof b, "%.1f", v);
  return b;
}

TEST(ReportLive, TheTableComesFromTheRecordsAndTheSimulator) {
  testing::TempDir dir;
  const fs::path out = dir.path() / "docs";
  const fs::path work = dir.path() / "work";
  fs::create_directories(out);
  // A results.md from an earlier `make report`: the live section goes in before its plots.
  std::ofstream(out / "results.md") << "# Results\n\n## Tables\n\nsimulated\n\n## Plots\n\nplots\n";

  const fs::path log = dir.path() / "report.log";
  const std::string command = "timeout -k 5 100 " +
                              shell_join({HBEAM_REPORT_PATH, "--live", "--controllers", "fixed,planner", "--plates", "6",
                                          "--jobs-per-group", "1", "--time-scale", "50", "--hbeamd", HBEAMD_PATH,
                                          "--out-dir", out.string(), "--work-dir", work.string()}) +
                              " >" + shell_quote(log.string()) + " 2>&1";
  const int status = std::system(command.c_str());
  ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << read_all(log);

  const std::string md = read_all(out / "results_live.md");
  const auto rows = table(md, "scheduler");
  ASSERT_EQ(rows.size(), 2u) << md;
  const sim::CellParams params;
  const std::uint64_t seed = sim::derive_seed(1, 6, 0);
  const sim::Job job = sim::generate_job(6, seed, params);
  for (const auto& row : rows) {
    const std::string key = row.at("scheduler");
    SCOPED_TRACE(key);
    ASSERT_TRUE(key == "fixed" || key == "planner") << key;
    EXPECT_EQ(row.at("hbeamd --controller"), "`" + key + "`");
    EXPECT_EQ(row.at("jobs"), "1");

    // The live side: the one job in this scheduler's record.
    std::vector<daemon::JobRow> history;
    {
      daemon::ProductionRecord record((work / key / "run1" / "cell.db").string(), false);
      history = record.history(10);
    }
    ASSERT_EQ(history.size(), 1u);
    const daemon::JobRow& r = history.front();
    ASSERT_TRUE(r.seed.has_value());
    EXPECT_EQ(*r.seed, seed);
    EXPECT_EQ(r.plates.size(), job.size());
    const bool done = r.status == "done";
    EXPECT_EQ(row.at("done live"), done ? "1" : "0");
    EXPECT_EQ(row.at("mean steps live"), one_decimal(done ? r.makespan_steps : params.max_steps));
    EXPECT_EQ(row.at("controller in the record"), r.controller);
    if (done && r.predicted_steps > 0) {
      char pct[64];
      std::snprintf(pct, sizeof pct, "%.2f%%",
                    100.0 * std::abs(static_cast<double>(r.makespan_steps) / r.predicted_steps - 1.0));
      EXPECT_EQ(row.at("prediction error"), pct);
    }

    // The simulated side: the same job with the same scheduler.
    sim::Environment env(params);
    sim::FixedPolicy fixed;
    sim::Planner planner;
    sim::Controller& c = key == "fixed" ? static_cast<sim::Controller&>(fixed) : planner;
    const sim::EpisodeResult e = sim::run_episode(env, c, job);
    EXPECT_EQ(row.at("done sim"), e.success ? "1" : "0");
    EXPECT_EQ(row.at("mean steps sim"), one_decimal(e.success ? e.makespan_steps : params.max_steps));
  }

  // Every job in the CSV, and the section spliced into results.md before the plots.
  const std::string csv = read_all(out / "results" / "live_jobs.csv");
  EXPECT_NE(csv.find("\"fixed\",\"fixed\",6," + std::to_string(seed) + ","), std::string::npos) << csv;
  EXPECT_NE(csv.find("\"planner\",\"planner\",6," + std::to_string(seed) + ","), std::string::npos) << csv;
  const std::string results = read_all(out / "results.md");
  const auto begin = results.find(kLiveBegin);
  const auto section = results.find(md);
  const auto plots = results.find("## Plots");
  EXPECT_NE(begin, std::string::npos) << results;
  EXPECT_NE(section, std::string::npos) << results;
  EXPECT_LT(begin, section);
  EXPECT_LT(section, plots);
  EXPECT_NE(results.find("simulated"), std::string::npos);
}

}  // namespace
}  // namespace hbeam::report
