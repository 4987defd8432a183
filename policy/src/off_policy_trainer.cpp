#include "hbeam/policy/off_policy_trainer.hpp"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <limits>
#include <span>
#include <stdexcept>

#include "hbeam/policy/learned_controller.hpp"
#include "hbeam/policy/networks.hpp"
#include "hbeam/policy/optimizers.hpp"
#include "hbeam/policy/q_network.hpp"
#include "hbeam/policy/replay_buffer.hpp"
#include "hbeam/policy/rng.hpp"
#include "hbeam/policy/squashed_gaussian.hpp"
#include "hbeam/sim/controller.hpp"
#include "hbeam/sim/environment.hpp"
#include "hbeam/sim/job_generator.hpp"
#include "hbeam/sim/observation.hpp"
#include "training_common.hpp"

namespace hbeam::policy {
namespace {

using Matf = Mat<float>;
using Vecf = Vec<float>;

using detail::kAgents;
using detail::kObsG;
using detail::kObsW;
using detail::kWelders;
// The critic's view: every agent's observation (gripper, then W1..W4), then every agent's action.
constexpr Index kJointObs = kObsG + kWelders * kObsW;
constexpr Index kCriticInput = kJointObs + kAgents;

ActorConfig actor_config(const OffPolicyConfig& c, Index input_dim) {
  ActorConfig a;
  a.trunk.input_dim = input_dim;
  a.trunk.hidden = {c.hidden, c.hidden};
  a.trunk.recurrent = false;
  a.trunk.rnn_hidden = c.hidden;
  a.action_dim = 1;
  a.log_std_init = c.log_std_init;
  a.squash = true;
  return a;
}

QNetworkConfig critic_config(const OffPolicyConfig& c) {
  QNetworkConfig q;
  q.input_dim = kCriticInput;
  q.hidden = {c.critic_hidden, c.critic_hidden};
  return q;
}

// Welder observations of joint observations (kJointObs x B) as kObsW x 4B, column b * 4 + k.
void split_welders(const Matf& joint, Matf& welders) {
  const Index b_count = joint.cols();
  welders.resize(kObsW, kWelders * b_count);
  for (Index b = 0; b < b_count; ++b) {
    for (Index k = 0; k < kWelders; ++k) welders.col(b * kWelders + k) = joint.block(kObsG + k * kObsW, b, kObsW, 1);
  }
}

void copy_actor(const Actor<float>& from, Actor<float>& to) {
  std::copy(from.parameters().begin(), from.parameters().end(), to.parameters().begin());
  to.set_input_stats(from.input_stats());
}

void copy_critic(const QNetwork<float>& from, QNetwork<float>& to) {
  std::copy(from.parameters().begin(), from.parameters().end(), to.parameters().begin());
  to.set_input_stats(from.input_stats());
}

AdamConfig adam(double lr) {
  AdamConfig a;
  a.lr = lr;
  return a;
}

// One environment with its job stream and the bookkeeping of its current episode.
struct EnvSlot {
  sim::Environment env;
  Rng rng;
  double episode_reward = 0.0;
  EnvSlot(const sim::CellParams& params, std::uint64_t seed) : env(params), rng(seed) {}
};

void observe_joint(const sim::Environment& env, float* out) {
  env.observe(sim::kGripper, std::span<float>(out, kObsG));
  for (Index k = 0; k < kWelders; ++k) {
    env.observe(static_cast<std::size_t>(k + 1), std::span<float>(out + kObsG + k * kObsW, kObsW));
  }
}

// An actor type's share of a joint batch: its actions (1 x n), masks (n) and log-probs.
struct ActorBatch {
  Matf obs;
  Matf mean;  // the actor's pre-tanh output
  Matf action;
  Vecf mask;
  Vecf log_prob;
  Matf eps;
  SquashedSample<float> sample;
};

}  // namespace

void OffPolicyConfig::validate() const {
  detail::validate_run_settings(
      "off-policy trainer", {min_plates, max_plates, envs, total_steps, threads, eval_every, eval_jobs});
  auto fail = [](const std::string& what) { throw std::invalid_argument("off-policy trainer: " + what); };
  if (steps_per_iteration < 1) fail("steps_per_iteration must be positive");
  if (buffer_capacity < batch_size || buffer_capacity > 10'000'000) fail("buffer_capacity must be batch_size..1e7");
  if (batch_size < 1 || batch_size > 65'536) fail("batch_size must be 1..65536");
  if (warmup_steps < 0) fail("warmup_steps must be non-negative");
  if (update_every < 1) fail("update_every must be positive");
  if (!(gamma > 0.0 && gamma <= 1.0)) fail("gamma must be in (0, 1]");
  if (!(tau > 0.0 && tau <= 1.0)) fail("tau must be in (0, 1]");
  if (!(actor_lr > 0.0) || !(critic_lr > 0.0) || !(alpha_lr > 0.0)) fail("learning rates must be positive");
  if (!(initial_alpha > 0.0)) fail("initial_alpha must be positive");
  if (!std::isfinite(target_entropy)) fail("target_entropy must be finite");
  if (!(exploration_std >= 0.0)) fail("exploration_std must be non-negative");
  if (!(action_l2 >= 0.0)) fail("action_l2 must be non-negative");
  if (!(reward_scale > 0.0)) fail("reward_scale must be positive");
  if (!(max_grad_norm > 0.0)) fail("max_grad_norm must be positive");
  if (hidden < 1 || hidden > 1024 || critic_hidden < 1 || critic_hidden > 1024) fail("widths must be 1..1024");
}

const char* to_string(OffPolicyAlgorithm algorithm) noexcept {
  return algorithm == OffPolicyAlgorithm::maddpg ? "maddpg" : "masac";
}

struct OffPolicyTrainer::Impl {
  OffPolicyConfig config;
  sim::CellParams params;
  bool sac;
  Actor<float> gripper, welder;
  Actor<float> gripper_target, welder_target;  // MADDPG's target policies
  QNetwork<float> q1, q2, q1_target, q2_target;  // q2: MASAC's twin
  Adam<float> gripper_opt, welder_opt, q1_opt, q2_opt;
  std::array<float, 2> log_alpha{};  // gripper, welder
  Adam<float> alpha_g_opt, alpha_w_opt;
  ReplayBuffer buffer;
  Rng noise_rng, replay_rng;
  std::vector<EnvSlot> envs;
  std::vector<sim::Job> validation_jobs;
  detail::BestModel best{Model{}};
  int iteration = 0;
  std::int64_t env_steps = 0;
  std::int64_t update_count = 0;
  std::int64_t update_credit = 0;
  Matf cur_obs;    // kJointObs x E
  Matf cur_active;  // kAgents x E
  // Accumulators of one iteration's updates.
  double actor_loss_sum = 0, critic_loss_sum = 0, entropy_sum = 0, grad_norm_sum = 0;
  int iteration_updates = 0;

  Impl(const OffPolicyConfig& c, const sim::CellParams& p)
      : config(c),
        params(p),
        sac(c.algorithm == OffPolicyAlgorithm::masac),
        gripper(actor_config(c, kObsG), sim::derive_seed(c.seed, 11, 0)),
        welder(actor_config(c, kObsW), sim::derive_seed(c.seed, 12, 0)),
        gripper_target(actor_config(c, kObsG), 0),
        welder_target(actor_config(c, kObsW), 0),
        q1(critic_config(c), sim::derive_seed(c.seed, 13, 0)),
        q2(critic_config(c), sim::derive_seed(c.seed, 14, 0)),
        q1_target(critic_config(c), 0),
        q2_target(critic_config(c), 0),
        gripper_opt(gripper.parameters().size(), adam(c.actor_lr)),
        welder_opt(welder.parameters().size(), adam(c.actor_lr)),
        q1_opt(q1.parameters().size(), adam(c.critic_lr)),
        q2_opt(q2.parameters().size(), adam(c.critic_lr)),
        alpha_g_opt(1, adam(c.alpha_lr)),
        alpha_w_opt(1, adam(c.alpha_lr)),
        buffer(c.buffer_capacity, kJointObs, kAgents),
        noise_rng(sim::derive_seed(c.seed, 15, 0)),
        replay_rng(sim::derive_seed(c.seed, 16, 0)) {
    log_alpha.fill(static_cast<float>(std::log(c.initial_alpha)));
    sync_targets();
    const auto E = static_cast<Index>(c.envs);
    cur_obs.resize(kJointObs, E);
    cur_active.resize(kAgents, E);
    for (Index e = 0; e < E; ++e) {
      envs.emplace_back(params, sim::derive_seed(c.seed, 17, static_cast<std::uint64_t>(e)));
      new_episode(e);
    }
    validation_jobs = sim::standard_jobs(params, c.min_plates, c.max_plates, c.eval_jobs,
                                         sim::derive_seed(c.seed, 0x7a11d, 0));
    best.reset(snapshot());
  }

  void sync_targets() {
    copy_actor(gripper, gripper_target);
    copy_actor(welder, welder_target);
    copy_critic(q1, q1_target);
    copy_critic(q2, q2_target);
  }

  void new_episode(Index e) {
    EnvSlot& slot = envs[static_cast<std::size_t>(e)];
    slot.env.reset(detail::random_training_job(params, config.min_plates, config.max_plates, slot.rng));
    slot.episode_reward = 0.0;
    observe(e);
  }

  void observe(Index e) {
    const sim::Environment& env = envs[static_cast<std::size_t>(e)].env;
    observe_joint(env, cur_obs.col(e).data());
    const auto mask = env.active_mask();
    for (Index a = 0; a < kAgents; ++a) cur_active(a, e) = mask[static_cast<std::size_t>(a)];
  }

  [[nodiscard]] std::int64_t total_iterations_of() const noexcept {
    const std::int64_t per = static_cast<std::int64_t>(config.envs) * config.steps_per_iteration;
    return (config.total_steps + per - 1) / per;
  }

  Model snapshot() const {
    Model m;
    m.obs_layout_version = static_cast<std::uint32_t>(sim::kObservationLayoutVersion);
    m.actors.push_back(make_actor_record(kGripperActor, gripper));
    m.actors.push_back(make_actor_record(kWelderActor, welder));
    return m;
  }

  [[nodiscard]] float alpha(int which) const noexcept { return std::exp(log_alpha[static_cast<std::size_t>(which)]); }

  Matf standard_normal(Index rows, Index cols) {
    Matf m(rows, cols);
    for (Index j = 0; j < cols; ++j) {
      for (Index i = 0; i < rows; ++i) m(i, j) = static_cast<float>(noise_rng.normal());
    }
    return m;
  }

  // The policy's actions for observations `obs` of one actor type: MASAC samples (and keeps what its
  // backward needs), MADDPG is deterministic. Inactive samples (mask 0) get action 0.
  void act(Actor<float>& net, ActorBatch& out) {
    const Index n = out.obs.cols();
    const auto& f = net.forward(out.obs, Matf(0, n), Vecf::Zero(n), n);
    out.mean = f.mean;
    if (sac) {
      out.eps = standard_normal(1, n);
      out.sample = squashed_gaussian_sample<float>(f.mean, f.log_std, out.eps);
      out.action = out.sample.action;
      out.log_prob = out.sample.log_prob;
    } else {
      out.action = f.mean.array().tanh().matrix();
      out.log_prob = Vecf::Zero(n);
    }
    out.action.array().rowwise() *= out.mask.transpose().array();
  }

  // The critic input [joint observations; actions], actions of the gripper (1 x B) and welders (1 x 4B).
  static Matf critic_input(const Matf& joint_obs, const Matf& g_action, const Matf& w_action) {
    const Index b_count = joint_obs.cols();
    Matf x(kCriticInput, b_count);
    x.topRows(kJointObs) = joint_obs;
    for (Index b = 0; b < b_count; ++b) {
      x(kJointObs, b) = g_action(0, b);
      for (Index k = 0; k < kWelders; ++k) x(kJointObs + 1 + k, b) = w_action(0, b * kWelders + k);
    }
    return x;
  }

  static void fill_batch(const Matf& joint_obs, const Matf& active, ActorBatch& g, ActorBatch& w) {
    g.obs = joint_obs.topRows(kObsG);
    g.mask = active.row(0).transpose();
    split_welders(joint_obs, w.obs);
    const Index b_count = joint_obs.cols();
    w.mask.resize(kWelders * b_count);
    for (Index b = 0; b < b_count; ++b) {
      for (Index k = 0; k < kWelders; ++k) w.mask(b * kWelders + k) = active(1 + k, b);
    }
  }

  // Team entropy term sum_agents alpha * log pi * mask per sample (MASAC), size B.
  Vecf entropy_term(const ActorBatch& g, const ActorBatch& w) const {
    const Index b_count = g.obs.cols();
    Vecf out(b_count);
    for (Index b = 0; b < b_count; ++b) {
      float s = alpha(0) * g.log_prob(b) * g.mask(b);
      for (Index k = 0; k < kWelders; ++k) {
        const Index j = b * kWelders + k;
        s += alpha(1) * w.log_prob(j) * w.mask(j);
      }
      out(b) = s;
    }
    return out;
  }

  double fit_critic(QNetwork<float>& q, Adam<float>& opt, const Matf& x, const Matf& y) {
    q.zero_grad();
    const Matf& v = q.forward(x);
    const auto n = static_cast<float>(x.cols());
    const Matf d = (v - y) / n;
    q.backward(d, nullptr);
    (void)clip_grad_norm<float>(q.gradients(), static_cast<float>(config.max_grad_norm));
    opt.step(q.parameters(), q.gradients());
    return 0.5 * static_cast<double>((v - y).squaredNorm()) / static_cast<double>(n);
  }

  // d(actor loss)/d(action, log-prob) of one actor type, through squash or tanh, into its network.
  double backprop_actor(Actor<float>& net, Adam<float>& opt, const ActorBatch& batch, const Matf& d_action,
                        float alpha_value, Index b_count) {
    const auto inv_b = 1.0f / static_cast<float>(b_count);
    Matf d_mean;
    if (sac) {
      const Vecf d_log_prob = batch.mask * (alpha_value * inv_b);
      Vecf d_log_std;
      squashed_gaussian_backward<float>(batch.sample, net.head().log_std(), batch.eps, d_action, d_log_prob, d_mean,
                                        d_log_std);
      net.backward_mean(d_mean, &d_log_std);
    } else {
      // Through a = tanh(mean), plus the penalty action_l2 * mean_active(mean^2) that keeps tanh unsaturated.
      const Matf& mean = batch.mean;
      const float active = std::max(batch.mask.sum(), 1.0f);
      d_mean = (d_action.array() * (1.0f - batch.action.array().square())).matrix();
      d_mean.array() += (mean.array().rowwise() * batch.mask.transpose().array()) *
                        (2.0f * static_cast<float>(config.action_l2) / active);
      net.backward_mean(d_mean, nullptr);
    }
    const float norm = clip_grad_norm<float>(net.gradients(), static_cast<float>(config.max_grad_norm));
    opt.step(net.parameters(), net.gradients());
    return static_cast<double>(norm);
  }

  void update() {
    ReplayBatch batch;
    buffer.sample(config.batch_size, replay_rng, batch);
    const Index B = batch.obs.cols();
    const auto gamma = static_cast<float>(config.gamma);
    const auto scale = static_cast<float>(config.reward_scale);

    // Targets: y = r + gamma (1 - terminal) (Q'(x', a') - entropy term), a' from the next observations.
    ActorBatch ng, nw;
    fill_batch(batch.next_obs, batch.next_active, ng, nw);
    Matf y(1, B);
    if (sac) {
      act(gripper, ng);
      act(welder, nw);
      const Matf xn = critic_input(batch.next_obs, ng.action, nw.action);
      const Matf qa = q1_target.forward(xn);
      const Matf qb = q2_target.forward(xn);
      const Vecf ent = entropy_term(ng, nw);
      for (Index b = 0; b < B; ++b) {
        const float next = std::min(qa(0, b), qb(0, b)) - ent(b);
        y(0, b) = scale * batch.reward(b) + gamma * (1.0f - batch.terminal(b)) * next;
      }
    } else {
      act(gripper_target, ng);
      act(welder_target, nw);
      const Matf xn = critic_input(batch.next_obs, ng.action, nw.action);
      const Matf qn = q1_target.forward(xn);
      for (Index b = 0; b < B; ++b) {
        y(0, b) = scale * batch.reward(b) + gamma * (1.0f - batch.terminal(b)) * qn(0, b);
      }
    }

    // Critics on the stored joint actions.
    Matf x(kCriticInput, B);
    x.topRows(kJointObs) = batch.obs;
    x.bottomRows(kAgents) = batch.actions;
    double critic_loss = fit_critic(q1, q1_opt, x, y);
    if (sac) critic_loss = 0.5 * (critic_loss + fit_critic(q2, q2_opt, x, y));

    // Actors: maximise Q (MASAC: the smaller twin, less the entropy term) at the current policy's actions.
    ActorBatch g, w;
    fill_batch(batch.obs, batch.active, g, w);
    gripper.zero_grad();
    welder.zero_grad();
    act(gripper, g);
    act(welder, w);
    const Matf xp = critic_input(batch.obs, g.action, w.action);
    const Matf va = q1.forward(xp);
    Matf d_qa = Matf::Constant(1, B, -1.0f / static_cast<float>(B));
    Matf dx;
    Vecf q_used(B);
    if (sac) {
      // Gradient flows through the smaller of the two values, per sample.
      const Matf vb = q2.forward(xp);
      Matf d_qb = Matf::Zero(1, B);
      for (Index b = 0; b < B; ++b) {
        q_used(b) = std::min(va(0, b), vb(0, b));
        if (vb(0, b) < va(0, b)) {
          d_qb(0, b) = d_qa(0, b);
          d_qa(0, b) = 0.0f;
        }
      }
      Matf dx_b;
      q2.backward(d_qb, &dx_b);
      q1.backward(d_qa, &dx);
      dx += dx_b;
    } else {
      q_used = va.row(0).transpose();
      q1.backward(d_qa, &dx);
    }
    Matf d_g(1, B), d_w(1, kWelders * B);
    for (Index b = 0; b < B; ++b) {
      d_g(0, b) = dx(kJointObs, b) * g.mask(b);
      for (Index k = 0; k < kWelders; ++k) {
        const Index j = b * kWelders + k;
        d_w(0, j) = dx(kJointObs + 1 + k, b) * w.mask(j);
      }
    }
    const Vecf ent = sac ? entropy_term(g, w) : Vecf::Zero(B);
    const double actor_loss = static_cast<double>((ent - q_used).mean());
    // act() ran each actor on this batch last, so their forward caches are the ones backward needs.
    const double gn_w = backprop_actor(welder, welder_opt, w, d_w, alpha(1), B);
    const double gn_g = backprop_actor(gripper, gripper_opt, g, d_g, alpha(0), B);

    double entropy = 0.0;
    if (sac) {
      const auto target = static_cast<float>(config.target_entropy);
      const auto tg = temperature_loss<float>(log_alpha[0], g.log_prob, g.mask, target);
      const auto tw = temperature_loss<float>(log_alpha[1], w.log_prob, w.mask, target);
      std::array<float, 1> p{log_alpha[0]}, d{tg.d_log_alpha};
      alpha_g_opt.step(p, d);
      log_alpha[0] = p[0];
      p = {log_alpha[1]};
      d = {tw.d_log_alpha};
      alpha_w_opt.step(p, d);
      log_alpha[1] = p[0];
      const float active = std::max(g.mask.sum() + w.mask.sum(), 1.0f);
      entropy = -static_cast<double>((g.log_prob.dot(g.mask) + w.log_prob.dot(w.mask)) / active);
    }

    const auto tau = static_cast<float>(config.tau);
    soft_update<float>(q1.parameters(), q1_target.parameters(), tau);
    if (sac) {
      soft_update<float>(q2.parameters(), q2_target.parameters(), tau);
    } else {
      soft_update<float>(gripper.parameters(), gripper_target.parameters(), tau);
      soft_update<float>(welder.parameters(), welder_target.parameters(), tau);
    }
    ++update_count;
    ++iteration_updates;
    actor_loss_sum += actor_loss;
    critic_loss_sum += critic_loss;
    entropy_sum += entropy;
    grad_norm_sum += 0.5 * (gn_g + gn_w);
  }

  // One joint step of every environment, storing the transitions.
  void step_all(std::vector<detail::EpisodeRecord>& finished, Matf& iteration_obs, Matf& iteration_critic,
                Index column) {
    const auto E = static_cast<Index>(config.envs);
    const bool warmup = env_steps < config.warmup_steps;
    ActorBatch g, w;
    fill_batch(cur_obs, cur_active, g, w);
    if (warmup) {
      g.action.resize(1, E);
      w.action.resize(1, kWelders * E);
      for (Index j = 0; j < E; ++j) g.action(0, j) = static_cast<float>(2.0 * noise_rng.uniform() - 1.0) * g.mask(j);
      for (Index j = 0; j < kWelders * E; ++j)
        w.action(0, j) = static_cast<float>(2.0 * noise_rng.uniform() - 1.0) * w.mask(j);
    } else {
      act(gripper, g);
      act(welder, w);
      if (!sac && config.exploration_std > 0.0) {
        const auto sd = static_cast<float>(config.exploration_std);
        for (Index j = 0; j < E; ++j)
          g.action(0, j) = std::clamp(g.action(0, j) + sd * static_cast<float>(noise_rng.normal()), -1.0f, 1.0f) * g.mask(j);
        for (Index j = 0; j < kWelders * E; ++j)
          w.action(0, j) = std::clamp(w.action(0, j) + sd * static_cast<float>(noise_rng.normal()), -1.0f, 1.0f) * w.mask(j);
      }
    }
    std::array<float, kAgents> action{};
    std::array<float, kAgents> next_active{};
    std::array<float, kJointObs> next_obs{};
    for (Index e = 0; e < E; ++e) {
      EnvSlot& slot = envs[static_cast<std::size_t>(e)];
      sim::Actions actions{};
      action[0] = g.action(0, e);
      for (Index k = 0; k < kWelders; ++k) action[static_cast<std::size_t>(k + 1)] = w.action(0, e * kWelders + k);
      for (std::size_t a = 0; a < sim::kAgentCount; ++a) actions[a] = static_cast<double>(action[a]);
      iteration_obs.col(column + e) = cur_obs.col(e);
      iteration_critic.block(0, column + e, kJointObs, 1) = cur_obs.col(e);
      for (Index a = 0; a < kAgents; ++a) iteration_critic(kJointObs + a, column + e) = action[static_cast<std::size_t>(a)];
      // The cell runs the shielded actions; the critic learns the value of what the policy chose.
      (void)sim::shield_actions(params, slot.env.job(), slot.env.state(), actions);
      const sim::StepResult r = slot.env.step(actions);
      slot.episode_reward += r.team_reward;
      observe_joint(slot.env, next_obs.data());
      const auto mask = slot.env.active_mask();
      std::copy(mask.begin(), mask.end(), next_active.begin());
      const sim::EpisodeResult res = slot.env.result();
      // A time-out is a truncation: its last state is bootstrapped like any other.
      const bool terminal = r.done && !res.timeout;
      const auto active_col = cur_active.col(e);
      buffer.add(std::span<const float>(cur_obs.col(e).data(), kJointObs), action,
                 std::span<const float>(active_col.data(), kAgents), static_cast<float>(r.team_reward), next_obs,
                 next_active, terminal);
      if (r.done) {
        finished.push_back({slot.env.job().size(), res.success, res.success ? res.makespan_steps : params.max_steps,
                            res.lb_steps, slot.episode_reward});
        new_episode(e);
      } else {
        cur_obs.col(e) = ConstVecMap<float>(next_obs.data(), kJointObs);
        for (Index a = 0; a < kAgents; ++a) cur_active(a, e) = next_active[static_cast<std::size_t>(a)];
      }
    }
    env_steps += E;
  }

  IterationStats iterate() {
    const auto start_time = std::chrono::steady_clock::now();
    ++iteration;
    IterationStats stats;
    stats.iteration = iteration;
    const auto E = static_cast<Index>(config.envs);
    const auto T = static_cast<Index>(config.steps_per_iteration);
    std::vector<std::vector<detail::EpisodeRecord>> finished(1);
    Matf iteration_obs(kJointObs, E * T), iteration_critic(kCriticInput, E * T);
    actor_loss_sum = critic_loss_sum = entropy_sum = grad_norm_sum = 0.0;
    iteration_updates = 0;
    for (Index t = 0; t < T; ++t) {
      step_all(finished[0], iteration_obs, iteration_critic, t * E);
      if (env_steps < config.warmup_steps || buffer.size() < config.batch_size) continue;
      update_credit += E;
      while (update_credit >= config.update_every) {
        update();
        update_credit -= config.update_every;
      }
    }
    // Input statistics move between iterations only; the targets take the same normalisation.
    Matf obs_w;
    split_welders(iteration_obs, obs_w);
    gripper.update_input_stats(iteration_obs.topRows(kObsG));
    welder.update_input_stats(obs_w);
    q1.update_input_stats(iteration_critic);
    q2.set_input_stats(q1.input_stats());
    gripper_target.set_input_stats(gripper.input_stats());
    welder_target.set_input_stats(welder.input_stats());
    q1_target.set_input_stats(q1.input_stats());
    q2_target.set_input_stats(q1.input_stats());

    detail::summarize_episodes(finished, stats);
    stats.env_steps = env_steps;
    const double n = std::max(iteration_updates, 1);
    stats.policy_loss = actor_loss_sum / n;
    stats.value_loss = critic_loss_sum / n;
    stats.entropy = entropy_sum / n;
    stats.grad_norm = grad_norm_sum / n;
    stats.actor_lr = config.actor_lr;
    stats.temperature = sac ? 0.5 * (static_cast<double>(alpha(0)) + static_cast<double>(alpha(1))) : 0.0;

    best.after_iteration(
        iteration, finished_run(), config.eval_every, [this] { return snapshot(); },
        [this](const Model& m) { return detail::validate_model(params, validation_jobs, m, config.threads); },
        stats);
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_time).count();
    stats.steps_per_second = static_cast<double>(E * T) / seconds;
    return stats;
  }

  [[nodiscard]] bool finished_run() const noexcept { return iteration >= total_iterations_of(); }
};

OffPolicyTrainer::OffPolicyTrainer(const OffPolicyConfig& config, const sim::CellParams& params) {
  config.validate();
  params.validate();
  impl_ = std::make_unique<Impl>(config, params);
}

OffPolicyTrainer::~OffPolicyTrainer() = default;

IterationStats OffPolicyTrainer::iterate() {
  return impl_->iterate();
}
bool OffPolicyTrainer::finished() const noexcept {
  return impl_->finished_run();
}
int OffPolicyTrainer::total_iterations() const noexcept {
  return static_cast<int>(impl_->total_iterations_of());
}
Model OffPolicyTrainer::model() const {
  return impl_->snapshot();
}
const Model& OffPolicyTrainer::best_model() const noexcept {
  return impl_->best.best();
}
std::int64_t OffPolicyTrainer::updates() const noexcept {
  return impl_->update_count;
}
double OffPolicyTrainer::mean_q(const Model& actors, Index samples) const {
  auto find = [&](const char* name) -> const ActorRecord& {
    for (const auto& a : actors.actors) {
      if (a.name == name) return a;
    }
    throw ModelError(std::string("model has no actor named '") + name + "'");
  };
  Actor<float> g = make_actor<float>(find(kGripperActor));
  Actor<float> w = make_actor<float>(find(kWelderActor));
  if (g.input_dim() != kObsG || w.input_dim() != kObsW) throw ModelError("actors of another observation size");
  Rng rng(0x9a11e);
  ReplayBatch batch;
  impl_->buffer.sample(samples, rng, batch);
  ActorBatch gb, wb;
  Impl::fill_batch(batch.obs, batch.active, gb, wb);
  auto deterministic = [](Actor<float>& net, ActorBatch& b) {
    const Index n = b.obs.cols();
    b.action = net.forward(b.obs, Matf(0, n), Vecf::Zero(n), n).mean.array().tanh().matrix();
    b.action.array().rowwise() *= b.mask.transpose().array();
  };
  deterministic(g, gb);
  deterministic(w, wb);
  QNetwork<float> q(impl_->q1.config(), 0);
  copy_critic(impl_->q1, q);
  return static_cast<double>(q.forward(Impl::critic_input(batch.obs, gb.action, wb.action)).mean());
}

std::pair<double, double> OffPolicyTrainer::temperatures() const noexcept {
  if (!impl_->sac) return {0.0, 0.0};
  return {static_cast<double>(impl_->alpha(0)), static_cast<double>(impl_->alpha(1))};
}

}  // namespace hbeam::policy
