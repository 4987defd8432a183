#pragma once

// A small two-actor model (gripper + shared welder) with a critic, for file/runtime tests.

#include <string>

#include "grad_check.hpp"
#include "hbeam/policy/model_file.hpp"
#include "hbeam/policy/networks.hpp"

namespace hbeam::policy::test {

inline constexpr Index kGripperObs = 6;
inline constexpr Index kWelderObs = 9;

template <typename Net>
void perturb_all(Net& net, Rng& rng, double scale) {
  for (auto& p : net.parameters()) p += static_cast<typename std::decay_t<decltype(p)>>(scale * rng.normal());
}

inline ActorConfig actor_config(Index obs, Index action_dim, bool recurrent) {
  ActorConfig cfg;
  cfg.trunk.input_dim = obs;
  cfg.trunk.hidden = {16, 16};
  cfg.trunk.rnn_hidden = 12;
  cfg.trunk.recurrent = recurrent;
  cfg.action_dim = action_dim;
  cfg.log_std_init = -0.5;
  return cfg;
}

/// Float actors with perturbed weights and non-trivial input statistics.
inline Model make_test_model(std::uint32_t obs_layout = 3, bool recurrent = true) {
  Rng rng(123);
  Model model;
  model.obs_layout_version = obs_layout;
  const auto add = [&](const std::string& name, Index obs, Index act, std::uint64_t seed) {
    Actor<float> a(actor_config(obs, act, recurrent), seed);
    perturb_all(a, rng, 0.2);
    Mat<float> history = randn(obs, 64, rng, 2.0).cast<float>();
    history.array() += 0.5F;
    a.update_input_stats(history);
    model.actors.push_back(make_actor_record(name, a));
  };
  add("gripper", kGripperObs, 1, 1);
  add("welder", kWelderObs, 2, 2);
  CriticConfig ccfg;
  ccfg.trunk.input_dim = kGripperObs + 4 * kWelderObs;
  ccfg.trunk.hidden = {16, 16};
  ccfg.trunk.rnn_hidden = 12;
  ccfg.trunk.recurrent = recurrent;
  ccfg.value_count = 5;
  Critic<float> critic(ccfg, 3);
  critic.update_input_stats(Mat<float>(randn(ccfg.trunk.input_dim, 20, rng).cast<float>()));
  ValueNormConfig vcfg;
  vcfg.dim = 5;
  ValueNorm vn(vcfg);
  vn.update<double>(randn(5, 10, rng, 4.0));
  model.critic = make_critic_record(critic, &vn);
  return model;
}

}  // namespace hbeam::policy::test
