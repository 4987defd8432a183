// Environment throughput: steps per second with and without building the learners' observations,
// whole episodes under the yardsticks, and one planner search.

#include <benchmark/benchmark.h>

#include <array>
#include <vector>

#include "hbeam/sim/environment.hpp"
#include "hbeam/sim/evaluation.hpp"
#include "hbeam/sim/fixed_policy.hpp"
#include "hbeam/sim/job_generator.hpp"
#include "hbeam/sim/observation.hpp"
#include "hbeam/sim/planner.hpp"

namespace {

using namespace hbeam::sim;

// Random actions in [-1, 1]; episodes restart when they end.
void BM_EnvironmentStep(benchmark::State& bench) {
  const CellParams params;
  Environment env(params);
  const Job job = generate_job(static_cast<std::size_t>(bench.range(0)), 1, params);
  env.reset(job);
  Random random(7);
  Actions actions{};
  for (auto _ : bench) {
    for (auto& a : actions) a = 2.0 * random.uniform() - 1.0;
    benchmark::DoNotOptimize(env.step(actions));
    if (env.done()) env.reset(job);
  }
  bench.SetItemsProcessed(bench.iterations());
}
BENCHMARK(BM_EnvironmentStep)->Arg(8)->Arg(32);

// A step plus what a learner reads each step: five local observations and the global state.
void BM_EnvironmentStepWithObservations(benchmark::State& bench) {
  const CellParams params;
  Environment env(params);
  const Job job = generate_job(static_cast<std::size_t>(bench.range(0)), 1, params);
  env.reset(job);
  Random random(7);
  Actions actions{};
  std::array<float, kGripperObservationSize> gripper{};
  std::array<float, kWelderObservationSize> welder{};
  std::array<float, kGlobalStateSize> global{};
  for (auto _ : bench) {
    for (auto& a : actions) a = 2.0 * random.uniform() - 1.0;
    benchmark::DoNotOptimize(env.step(actions));
    if (env.done()) env.reset(job);
    env.observe(kGripper, gripper);
    for (std::size_t w = kW1; w <= kW4; ++w) env.observe(w, welder);
    env.global_state(global);
    benchmark::DoNotOptimize(gripper.data());
    benchmark::DoNotOptimize(welder.data());
    benchmark::DoNotOptimize(global.data());
  }
  bench.SetItemsProcessed(bench.iterations());
}
BENCHMARK(BM_EnvironmentStepWithObservations)->Arg(8)->Arg(32);

// Whole 8-plate episodes under the fixed policy; items are environment steps.
void BM_FixedPolicyEpisode(benchmark::State& bench) {
  const CellParams params;
  Environment env(params);
  FixedPolicy fixed;
  const Job job = generate_job(8, 3, params);
  std::int64_t steps = 0;
  for (auto _ : bench) steps += run_episode(env, fixed, job).makespan_steps;
  bench.SetItemsProcessed(steps);
}
BENCHMARK(BM_FixedPolicyEpisode);

// One planner search for a fresh 8-plate job (each evaluation simulates a whole episode).
void BM_PlannerSearch(benchmark::State& bench) {
  const CellParams params;
  const Planner planner;
  std::uint64_t seed = 0;
  for (auto _ : bench) {
    const Job job = generate_job(8, ++seed, params);
    benchmark::DoNotOptimize(planner.search(params, job, initial_state(params, job)));
  }
}
BENCHMARK(BM_PlannerSearch)->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
