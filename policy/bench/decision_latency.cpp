#include "decision_latency.hpp"

#include <algorithm>
#include <chrono>
#include <numeric>
#include <stdexcept>

namespace hbeam::policy::bench {

namespace {
RunningMeanStd random_stats(Index dim, Rng& rng) {
  Eigen::VectorXd mean(dim);
  Eigen::VectorXd var(dim);
  for (Index i = 0; i < dim; ++i) {
    mean(i) = rng.normal();
    var(i) = 0.5 + rng.uniform();
  }
  RunningMeanStd stats(dim);
  stats.set_state(1000.0, mean, var);
  return stats;
}

template <typename Net>
void perturb(Net& net, Rng& rng) {
  // Fresh networks have a near-zero action head; perturb every weight so the timing runs on
  // generic values (no denormals, no all-zero shortcuts).
  for (auto& p : net.parameters()) p += static_cast<float>(0.05 * rng.normal());
}
}  // namespace

Model make_cell_model(Index gripper_obs, Index welder_obs, Index action_dim, bool recurrent,
                      std::uint64_t seed) {
  Rng rng(seed);
  Model model;
  model.obs_layout_version = 1;
  const auto add_actor = [&](const char* name, Index obs, std::uint64_t s) {
    ActorConfig cfg;
    cfg.trunk.input_dim = obs;
    cfg.trunk.recurrent = recurrent;
    cfg.action_dim = action_dim;
    Actor<float> actor(cfg, s);
    perturb(actor, rng);
    actor.set_input_stats(random_stats(obs, rng));
    model.actors.push_back(make_actor_record(name, actor));
  };
  add_actor("gripper", gripper_obs, seed + 1);
  add_actor("welder", welder_obs, seed + 2);
  CriticConfig ccfg;
  ccfg.trunk.input_dim = gripper_obs + 4 * welder_obs;
  ccfg.trunk.recurrent = recurrent;
  ccfg.value_count = 5;
  Critic<float> critic(ccfg, seed + 3);
  model.critic = make_critic_record(critic);
  return model;
}

LatencyReport measure_decision_latency(ActorRuntime& runtime, std::span<const AgentId> agents,
                                       std::span<const std::vector<float>> observations,
                                       std::size_t decisions, std::size_t warmup) {
  if (agents.size() != observations.size() || decisions == 0) {
    throw std::invalid_argument("measure_decision_latency: one observation per agent, decisions > 0");
  }
  std::vector<std::vector<float>> actions;
  for (const AgentId a : agents) actions.emplace_back(static_cast<std::size_t>(runtime.action_dim(a)));
  std::vector<double> samples(decisions);
  LatencyReport report;
  using Clock = std::chrono::steady_clock;
  for (std::size_t k = 0; k < warmup + decisions; ++k) {
    const auto t0 = Clock::now();
    for (std::size_t i = 0; i < agents.size(); ++i) {
      if (runtime.act(agents[i], observations[i], actions[i]) != ActStatus::ok) ++report.failures;
    }
    const auto t1 = Clock::now();
    if (k >= warmup) {
      samples[k - warmup] = std::chrono::duration<double, std::micro>(t1 - t0).count();
    }
  }
  report.decisions = decisions;
  report.mean_us = std::accumulate(samples.begin(), samples.end(), 0.0) / static_cast<double>(decisions);
  std::sort(samples.begin(), samples.end());
  const auto at = [&](double q) {
    const auto idx = static_cast<std::size_t>(q * static_cast<double>(decisions - 1));
    return samples[idx];
  };
  report.p50_us = at(0.50);
  report.p99_us = at(0.99);
  report.max_us = samples.back();
  return report;
}

}  // namespace hbeam::policy::bench
