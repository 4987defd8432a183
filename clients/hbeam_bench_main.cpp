// hbeam-bench: the project's latency benchmarks, one sub-command each, printing JSON with --json.
//   hbeam-bench decision [--model FILE] [--decisions N] [--json]   one decision of all five agents
//                                     (on the kernel the CPU runs best; HBEAM_KERNEL=baseline forces SSE2)
//   hbeam-bench rtt [...]                                          station round trip vs libmodbus
//   hbeam-bench history [...]                                      control step while clients page the record

#include <sched.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "hbeam/clients/arg_walker.hpp"
#include "hbeam/policy/learned_controller.hpp"
#include "hbeam/policy/model_file.hpp"
#include "hbeam/sim/job_generator.hpp"
#include "hbeam/sim/planner.hpp"

int run_rtt_bench(int argc, char** argv);  // clients/bench_rtt.cpp
int bench_fanout_main(int argc, char** argv);  // clients/bench_fanout.cpp
int bench_tick_main(int argc, char** argv);  // clients/bench_tick.cpp
int bench_history_main(int argc, char** argv);  // clients/bench_history.cpp
int bench_mqtt_main(int argc, char** argv);  // clients/bench_mqtt.cpp

namespace {

constexpr const char* kUsage =
    "usage: hbeam-bench decision [--model FILE] [--decisions N] [--json]\n"
    "         (HBEAM_KERNEL=baseline or avx2 forces the inference kernel; auto by default)\n"
    "       hbeam-bench rtt [--count N] [--warmup N] [--json]\n"
    "       hbeam-bench fanout [--clients N] [--seconds S] [--json]\n"
    "       hbeam-bench tick [--steps N] [--json]\n"
    "       hbeam-bench history [--jobs N] [--clients K] [--steps S] [--time-scale X] [--json]\n"
    "       hbeam-bench mqtt [--broker HOST:PORT] [--time-scale K] [--plates N] [--seed S] [--toggles N] [--json]\n";

// Pins the process to one core, so that a decision is measured on one core as the daemon runs it.
bool pin_to_one_core() {
  cpu_set_t set;
  CPU_ZERO(&set);
  CPU_SET(0, &set);
  return sched_setaffinity(0, sizeof set, &set) == 0;
}

int run_decision_bench(int argc, char** argv) {
  std::string model_path = "models/rmappo.hbm";
  std::size_t decisions = 20000;
  bool json = false;
  try {
    hbeam::clients::ArgWalker args(argc, argv);
    while (args.next()) {
      if (args.is("--model")) {
        model_path = args.value();
      } else if (args.is("--decisions")) {
        decisions = args.whole<std::size_t>(1, 100'000'000);
      } else if (args.is("--json")) {
        json = true;
      } else {
        args.unknown();
      }
    }
  } catch (const hbeam::clients::ArgError& e) {
    std::cerr << "hbeam-bench decision: " << e.what() << "\n" << kUsage;
    return 2;
  }
  hbeam::policy::Model model;
  try {
    model = hbeam::policy::load_model(model_path);
    (void)hbeam::policy::process_kernel();  // a bad HBEAM_KERNEL is an error here, not a crash below
  } catch (const std::exception& e) {
    std::cerr << "hbeam-bench decision: " << e.what() << "\n";
    return 2;
  }
  const bool pinned = pin_to_one_core();

  // Real states: an 8-plate job served by the planner, recorded step by step.
  const hbeam::sim::CellParams params;
  const hbeam::sim::Job job = hbeam::sim::generate_job(8, 2026, params);
  hbeam::sim::Environment env(params);
  hbeam::sim::Planner planner;
  std::vector<hbeam::sim::CellState> states;
  env.reset(job);
  planner.reset(params, job, env.state());
  hbeam::sim::Actions actions{};
  while (!env.done()) {
    states.push_back(env.state());
    planner.decide(params, job, env.state(), actions);
    (void)env.step(actions);
  }

  // One decision: the five observations built by sim and the five actor steps, hidden states carried.
  hbeam::policy::LearnedController controller(model, hbeam::policy::algorithm_name(model));
  controller.reset(params, job, states.front());
  std::vector<double> micros;
  micros.reserve(decisions);
  const std::size_t warmup = std::min<std::size_t>(1000, decisions);
  for (std::size_t i = 0; i < decisions + warmup; ++i) {
    const hbeam::sim::CellState& s = states[i % states.size()];
    if (i % states.size() == 0) controller.reset(params, job, s);
    const auto t0 = std::chrono::steady_clock::now();
    controller.decide(params, job, s, actions);
    const auto t1 = std::chrono::steady_clock::now();
    if (i >= warmup) micros.push_back(std::chrono::duration<double, std::micro>(t1 - t0).count());
  }
  std::sort(micros.begin(), micros.end());
  auto pct = [&](double p) {
    return micros[static_cast<std::size_t>(p * static_cast<double>(micros.size() - 1))];
  };
  double mean = 0.0;
  for (double m : micros) mean += m;
  mean /= static_cast<double>(micros.size());
  const nlohmann::json out = {
      {"p50_us", pct(0.50)},         {"p99_us", pct(0.99)},
      {"max_us", micros.back()},     {"mean_us", mean},
      {"decisions", micros.size()},  {"agents", hbeam::sim::kAgentCount},
      {"model", model_path},         {"algorithm", hbeam::policy::algorithm_name(model)},
      {"kernel", hbeam::policy::to_string(controller.kernel_isa())},
      {"kernel_reason", hbeam::policy::process_kernel().reason},
      {"pinned_to_one_core", pinned}};
  if (json) {
    std::cout << out.dump() << "\n";
  } else {
    std::printf("decision of 5 agents (%s, %s, %s kernel: %s): p50 %.2f us, p99 %.2f us, max %.2f us over %zu "
                "decisions\n",
                model_path.c_str(), hbeam::policy::algorithm_name(model).c_str(),
                hbeam::policy::to_string(controller.kernel_isa()), hbeam::policy::process_kernel().reason.c_str(),
                pct(0.50), pct(0.99), micros.back(), micros.size());
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2 || std::strcmp(argv[1], "--help") == 0 || std::strcmp(argv[1], "-h") == 0) {
    std::cout << kUsage;
    return argc < 2 ? 2 : 0;
  }
  const std::string command = argv[1];
  if (command == "decision") return run_decision_bench(argc - 1, argv + 1);
  if (command == "rtt") return run_rtt_bench(argc - 1, argv + 1);
  if (command == "fanout") return bench_fanout_main(argc - 1, argv + 1);
  if (command == "tick") return bench_tick_main(argc - 1, argv + 1);
  if (command == "history") return bench_history_main(argc - 1, argv + 1);
  if (command == "mqtt") return bench_mqtt_main(argc - 1, argv + 1);
  std::cerr << "hbeam-bench: unknown benchmark '" << command << "'\n" << kUsage;
  return 2;
}
