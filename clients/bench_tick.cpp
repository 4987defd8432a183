// hbeam-bench tick: one control step of the daemon's Cell, measured on its own step path against five
// emulated stations over loopback TCP: the five state reads, the decision (production cycle,
// observations, policy, shield) and the dispatch of the commands. Jobs run back to back until the
// steps are counted.

#include "hbeam/daemon/cell.hpp"  // first: Asio headers

#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>
#include <stdlib.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

#include "hbeam/clients/arg_walker.hpp"
#include "hbeam/daemon/emulated_stations.hpp"
#include "hbeam/daemon/production_record.hpp"
#include "hbeam/daemon/realtime.hpp"
#include "hbeam/sim/job_generator.hpp"

int bench_tick_main(int argc, char** argv);

namespace {

namespace asio = boost::asio;

constexpr const char* kTickUsage =
    "usage: hbeam-bench tick [--steps N] [--plates N] [--time-scale K] [--model FILE] [--realtime-priority N]\n"
    "                        [--no-full-sync] [--json]\n"
    "  --steps N       control steps to measure (default 2000)\n"
    "  --plates N      plates of each job run (default 8)\n"
    "  --time-scale K  station seconds per wall second (default 20: a 5 ms step period)\n"
    "  --model FILE    learned model (default models/rmappo.hbm when present, else the planner)\n"
    "  --realtime-priority N  the loop's and the stations' threads SCHED_FIFO at N, as hbeamd's\n"
    "                  realtime_priority (default 0: normal priority)\n"
    "  --no-full-sync  the record with synchronous=NORMAL (hbeamd's db_full_sync false); by default FULL,\n"
    "                  as hbeamd keeps it\n";

struct TickOptions {
  std::size_t steps = 2000;
  std::size_t plates = 8;
  double time_scale = 20.0;
  std::string model;
  int realtime_priority = 0;
  bool full_sync = true;
  bool json = false;
};

double at(const std::vector<double>& sorted, double q) {
  return sorted[static_cast<std::size_t>(q * static_cast<double>(sorted.size() - 1))];
}

nlohmann::json summary(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  double mean = 0.0;
  for (double x : v) mean += x;
  mean /= static_cast<double>(v.size());
  return {{"p50_us", at(v, 0.5)}, {"p99_us", at(v, 0.99)}, {"max_us", v.back()}, {"mean_us", mean}};
}

}  // namespace

int bench_tick_main(int argc, char** argv) {
  TickOptions o;
  if (std::filesystem::exists("models/rmappo.hbm")) o.model = "models/rmappo.hbm";
  try {
    hbeam::clients::ArgWalker args(argc, argv);
    while (args.next()) {
      if (args.is("--steps")) {
        o.steps = args.whole<std::size_t>(10, 10'000'000);
      } else if (args.is("--plates")) {
        o.plates = args.whole<std::size_t>(1, hbeam::sim::kMaxPlates);
      } else if (args.is("--time-scale")) {
        o.time_scale = args.number();
      } else if (args.is("--model")) {
        o.model = args.value();
      } else if (args.is("--realtime-priority")) {
        o.realtime_priority = args.whole<int>(0, hbeam::daemon::kMaxRealtimePriority);
      } else if (args.is("--no-full-sync")) {
        o.full_sync = false;
      } else if (args.is("--json")) {
        o.json = true;
      } else if (args.is("--help") || args.is("-h")) {
        std::cout << kTickUsage;
        return 0;
      } else {
        args.unknown();
      }
    }
  } catch (const hbeam::clients::ArgError& e) {
    std::cerr << "hbeam-bench tick: " << e.what() << "\n" << kTickUsage;
    return 2;
  }

  spdlog::set_default_logger(spdlog::stderr_color_mt("hbeam-bench-tick"));  // stdout is the figures (--json)
  spdlog::set_level(spdlog::level::warn);  // the cell logs every plate and job
  hbeam::daemon::DaemonConfig cfg;
  cfg.time_scale = o.time_scale;
  cfg.model = o.model;
  cfg.realtime_priority = o.realtime_priority;
  cfg.db_full_sync = o.full_sync;
  try {
    cfg.validate();
  } catch (const hbeam::daemon::ConfigError& e) {
    std::cerr << "hbeam-bench tick: " << e.what() << "\n";
    return 2;
  }
  if (o.plates > static_cast<std::size_t>(cfg.cell.max_plates)) {
    std::cerr << "hbeam-bench tick: --plates goes beyond max_plates = " << cfg.cell.max_plates << "\n";
    return 2;
  }
  // This thread runs the loop, as hbeamd's main thread does; the stations' thread sets its own.
  if (o.realtime_priority > 0) {
    if (auto ec = hbeam::daemon::enter_realtime(o.realtime_priority)) {
      std::cerr << "hbeam-bench tick: --realtime-priority " << o.realtime_priority << ": " << ec.message() << "\n";
      return 1;
    }
  }
  const int realtime = hbeam::daemon::realtime_priority();
  char dir_template[] = "/tmp/hbeam-bench-tick-XXXXXX";
  if (::mkdtemp(dir_template) == nullptr) {
    std::cerr << "hbeam-bench tick: cannot create a temporary folder\n";
    return 1;
  }
  const std::filesystem::path dir(dir_template);

  // The five stations on their own io_context and thread, as separate machines would be.
  auto stations = std::make_unique<hbeam::daemon::EmulatedStations>(cfg);
  const auto endpoints = stations->endpoints();

  std::vector<double> step_us, read_us, decide_us;
  step_us.reserve(o.steps);
  read_us.reserve(o.steps);
  decide_us.reserve(o.steps);
  std::string error;
  std::size_t jobs = 0;
  nlohmann::json metrics;
  std::string controller;
  try {
    asio::io_context io;
    // As hbeamd keeps it: synchronous=FULL unless --no-full-sync (a plate or a checkpoint waits for the disk).
    hbeam::daemon::ProductionRecord record((dir / "bench.db").string(), cfg.db_full_sync);
    hbeam::daemon::Cell cell(io, cfg, endpoints, record);
    controller = cell.controller_name();
    cell.set_step_observer([&](const hbeam::daemon::Cell::StepTiming& t) {
      if (step_us.size() >= o.steps) return;
      step_us.push_back(t.step_us);
      read_us.push_back(t.read_us);
      decide_us.push_back(t.decide_us);
    });
    cell.start();
    asio::steady_timer poll(io);
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(30) +
                          std::chrono::duration_cast<std::chrono::seconds>(cfg.step_period() * o.steps * 3);
    bool finishing = false;
    std::uint64_t seed = 1;
    std::function<void()> check = [&] {
      if (finishing) return;
      const bool done = step_us.size() >= o.steps;
      if (!done && cell.mode() == hbeam::daemon::Cell::Mode::kFault) error = cell.status()["fault"].dump();
      if (!done && error.empty() && std::chrono::steady_clock::now() > deadline)
        error = "the steps were not counted in time (" + std::to_string(step_us.size()) + " of " +
                std::to_string(o.steps) + ")";
      if (done || !error.empty()) {
        finishing = true;
        metrics = cell.metrics();
        cell.shutdown([&] { io.stop(); });
        return;
      }
      if (cell.mode() == hbeam::daemon::Cell::Mode::kIdle) {
        const std::uint64_t job_seed = seed++;
        const auto job = hbeam::sim::generate_job(o.plates, job_seed, cfg.cell);
        const auto r = cell.start_job(job, job_seed);
        if (r.ok) ++jobs;
      }
      poll.expires_after(std::chrono::milliseconds(10));
      poll.async_wait([&](const boost::system::error_code& ec) {
        if (!ec) check();
      });
    };
    check();
    io.run();
  } catch (const std::exception& e) {
    error = e.what();
  }
  // Steps the stations' thread ran a whole period late: the machine, not the loop, stalled then.
  std::uint64_t catch_up = 0;
  for (std::size_t i = 0; i < hbeam::sim::kAgentCount; ++i) catch_up += stations->catch_up_steps(i);
  stations.reset();
  std::error_code ignored;
  std::filesystem::remove_all(dir, ignored);

  if (!error.empty()) {
    std::cerr << "hbeam-bench tick: " << error << "\n";
    return 1;
  }
  const nlohmann::json step = summary(step_us);
  const nlohmann::json out = {
      {"benchmark", "tick"},
      {"p50_us", step["p50_us"]},
      {"p99_us", step["p99_us"]},
      {"max_us", step["max_us"]},
      {"mean_us", step["mean_us"]},
      {"steps", step_us.size()},
      {"read_five", summary(read_us)},
      {"decide_dispatch", summary(decide_us)},
      {"period_us", static_cast<double>(cfg.step_period().count()) / 1000.0},
      {"overruns", metrics.value("overruns", 0)},
      {"late_periods", metrics.value("late_periods", 0)},
      {"watchdog_recoveries", metrics.value("watchdog_recoveries", 0)},
      {"station_catch_up_steps", catch_up},
      {"db_full_sync", o.full_sync},
      {"realtime_priority", realtime},
      {"jobs", jobs},
      {"plates_per_job", o.plates},
      {"time_scale", o.time_scale},
      {"controller", controller},
  };
  if (o.json) {
    std::cout << out.dump() << "\n";
  } else {
    std::printf("control step (5 reads + decision + dispatch, %s, %zu steps over %zu jobs, period %.0f us):\n",
                controller.c_str(), step_us.size(), jobs, out["period_us"].get<double>());
    std::printf("  whole step   p50 %7.1f us  p99 %7.1f us  max %7.1f us\n", step["p50_us"].get<double>(),
                step["p99_us"].get<double>(), step["max_us"].get<double>());
    std::printf("  five reads   p50 %7.1f us  p99 %7.1f us\n", out["read_five"]["p50_us"].get<double>(),
                out["read_five"]["p99_us"].get<double>());
    std::printf("  decide+send  p50 %7.1f us  p99 %7.1f us\n", out["decide_dispatch"]["p50_us"].get<double>(),
                out["decide_dispatch"]["p99_us"].get<double>());
    std::printf("  overruns %lld, late periods %lld, stations' catch-up steps %llu\n",
                static_cast<long long>(out["overruns"].get<std::int64_t>()),
                static_cast<long long>(out["late_periods"].get<std::int64_t>()),
                static_cast<unsigned long long>(catch_up));
  }
  return 0;
}
