// hbeam-policy-bench: latency of one deterministic decision for the cell's five agents
// (G actor + four calls of the shared welder actor), hidden 64, on the calling thread.
//
//   hbeam-policy-bench [--decisions N] [--gripper-obs D] [--welder-obs D] [--action-dim A]
//                      [--mlp] [--cpu K]

#include <sched.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>

#include "decision_latency.hpp"

namespace {
long arg_value(int& i, int argc, char** argv) {
  if (i + 1 >= argc) {
    std::fprintf(stderr, "missing value after %s\n", argv[i]);
    std::exit(2);
  }
  return std::strtol(argv[++i], nullptr, 10);
}
}  // namespace

int main(int argc, char** argv) {
  using namespace hbeam::policy;
  long decisions = 20000;
  long gripper_obs = 32;
  long welder_obs = 36;
  long action_dim = 1;
  long cpu = -1;
  bool recurrent = true;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--decisions") decisions = arg_value(i, argc, argv);
    else if (a == "--gripper-obs") gripper_obs = arg_value(i, argc, argv);
    else if (a == "--welder-obs") welder_obs = arg_value(i, argc, argv);
    else if (a == "--action-dim") action_dim = arg_value(i, argc, argv);
    else if (a == "--cpu") cpu = arg_value(i, argc, argv);
    else if (a == "--mlp") recurrent = false;
    else {
      std::fprintf(stderr, "usage: %s [--decisions N] [--gripper-obs D] [--welder-obs D] "
                           "[--action-dim A] [--mlp] [--cpu K]\n", argv[0]);
      return 2;
    }
  }
  if (decisions <= 0 || gripper_obs <= 0 || welder_obs <= 0 || action_dim <= 0) {
    std::fprintf(stderr, "all sizes must be positive\n");
    return 2;
  }
  if (cpu >= 0) {
    cpu_set_t set;
    CPU_ZERO(&set);
    CPU_SET(static_cast<std::size_t>(cpu), &set);
    if (sched_setaffinity(0, sizeof set, &set) != 0) std::perror("sched_setaffinity");
  }
  const Model model = bench::make_cell_model(gripper_obs, welder_obs, action_dim, recurrent, 7);
  ActorRuntime runtime(model);
  std::vector<AgentId> agents{runtime.add_agent("gripper")};
  for (int w = 0; w < 4; ++w) agents.push_back(runtime.add_agent("welder"));
  Rng rng(99);
  std::vector<std::vector<float>> obs;
  for (const AgentId a : agents) {
    std::vector<float> o(static_cast<std::size_t>(runtime.observation_dim(a)));
    for (float& v : o) v = static_cast<float>(rng.normal());
    obs.push_back(std::move(o));
  }
  const auto r = bench::measure_decision_latency(runtime, agents, obs,
                                                 static_cast<std::size_t>(decisions), 2000);
  std::printf("decision = 5 act() calls (gripper obs %ld, welder obs %ld, action %ld, %s 64)\n",
              gripper_obs, welder_obs, action_dim, recurrent ? "GRU" : "MLP");
  std::printf("decisions %zu  p50 %.2f us  p99 %.2f us  max %.2f us  mean %.2f us  failures %zu\n",
              r.decisions, r.p50_us, r.p99_us, r.max_us, r.mean_us, r.failures);
  return r.failures == 0 ? 0 : 1;
}
