#pragma once
/// @file The values that bootstrap each agent's return where a rollout or a time limit cuts an
/// episode.
///
/// Every value head of the shared critic estimates the same thing, the team's discounted return from
/// the global state, but each is trained only on the steps where its agent decides (advantage.hpp).
/// Where an agent is masked its own head is an output nothing ever trained, so it must not be read:
/// a masked agent is bootstrapped with the heads of the agents that decide there. Where nobody
/// decides the environment drives every robot (masked actions are ignored, the dynamics are
/// deterministic), so a copy is stepped to the first state where somebody decides and the rewards on
/// the way are counted exactly.

#include <algorithm>
#include <array>
#include <cmath>

#include "hbeam/sim/environment.hpp"

namespace hbeam::policy {

/// Longest forced path bootstrap_values follows before it settles for the heads' mean there.
inline constexpr int kMaxBootstrapLookahead = 2000;

/// Per agent, the value bootstrapping its return from the environment's current state, in return
/// units. `values(env)` returns every head's value (return units) at env's state; it is called on each
/// state of the forced path in order (a recurrent critic advances its hidden state on each), first
/// on the current one. An agent deciding now gets its own head; a masked one the mean of the heads
/// of those deciding; when nobody decides, the copy's path is followed as the file comment says, and
/// an episode ending on it adds nothing after its last reward.
template <typename Values>
[[nodiscard]] std::array<float, sim::kAgentCount> bootstrap_values(const sim::Environment& env, float gamma,
                                                                   Values&& values) {
  std::array<float, sim::kAgentCount> out{};
  if (env.done()) return out;
  auto mean_of_active = [](const std::array<float, sim::kAgentCount>& v,
                           const std::array<float, sim::kAgentCount>& mask, float& mean) {
    float sum = 0.0f;
    float n = 0.0f;
    for (std::size_t a = 0; a < sim::kAgentCount; ++a) {
      if (mask[a] != 0.0f) {
        sum += v[a];
        n += 1.0f;
      }
    }
    if (n == 0.0f) return false;
    mean = sum / n;
    return true;
  };
  const std::array<float, sim::kAgentCount> v = values(env);
  const std::array<float, sim::kAgentCount> mask = env.active_mask();
  float shared = 0.0f;
  if (mean_of_active(v, mask, shared)) {
    for (std::size_t a = 0; a < sim::kAgentCount; ++a) out[a] = mask[a] != 0.0f ? v[a] : shared;
    return out;
  }
  sim::Environment copy = env;
  const sim::Actions idle{};
  float sum = 0.0f;
  float discount = 1.0f;
  float tail = 0.0f;
  for (int k = 0; k < kMaxBootstrapLookahead; ++k) {
    const sim::StepResult r = copy.step(idle);
    sum += discount * static_cast<float>(r.team_reward);
    discount *= gamma;
    if (r.done) {
      tail = 0.0f;
      break;
    }
    const std::array<float, sim::kAgentCount> next = values(copy);
    if (mean_of_active(next, copy.active_mask(), tail)) break;
    float all = 0.0f;
    for (const float x : next) all += x;
    tail = all / static_cast<float>(sim::kAgentCount);  // Kept only if the path is too long.
  }
  std::fill(out.begin(), out.end(), sum + discount * tail);
  return out;
}

}  // namespace hbeam::policy
