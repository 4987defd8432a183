#include "hbeam/policy/mappo_trainer.hpp"

#include <algorithm>
#include <array>
#include <bit>
#include <chrono>
#include <cmath>
#include <limits>
#include <numbers>
#include <optional>
#include <stdexcept>

#include "hbeam/policy/actor_runtime.hpp"
#include "hbeam/policy/advantage.hpp"
#include "hbeam/policy/bootstrap.hpp"
#include "hbeam/policy/learned_controller.hpp"
#include "hbeam/policy/losses.hpp"
#include "hbeam/policy/networks.hpp"
#include "hbeam/policy/optimizers.hpp"
#include "hbeam/policy/rng.hpp"
#include "hbeam/policy/value_norm.hpp"
#include "hbeam/sim/controller.hpp"
#include "hbeam/sim/environment.hpp"
#include "hbeam/sim/job_generator.hpp"
#include "hbeam/sim/lowest_first_policy.hpp"
#include "hbeam/sim/observation.hpp"
#include "training_common.hpp"

namespace hbeam::policy {
namespace {

using detail::EpisodeRecord;
using detail::parallel_for;
using Matf = Mat<float>;
using Vecf = Vec<float>;

using detail::kAgents;
using detail::kObsG;
using detail::kObsW;
using detail::kWelders;
using detail::kState;

TrunkConfig trunk_config(const TrainerConfig& c, Index input_dim) {
  TrunkConfig t;
  t.input_dim = input_dim;
  t.hidden = {c.hidden, c.hidden};
  t.recurrent = c.recurrent;
  t.rnn_hidden = c.hidden;
  t.input_std_floor = c.input_std_floor;
  return t;
}

ActorConfig actor_config(const TrainerConfig& c, Index input_dim) {
  ActorConfig a;
  a.trunk = trunk_config(c, input_dim);
  a.action_dim = 1;
  a.log_std_init = c.log_std_init;
  a.log_std_min = c.log_std_min;
  return a;
}

CriticConfig critic_config(const TrainerConfig& c) {
  CriticConfig k;
  k.trunk = trunk_config(c, kState);
  k.value_count = kAgents;
  return k;
}

template <typename Net>
void copy_network(const Net& from, Net& to) {
  std::copy(from.parameters().begin(), from.parameters().end(), to.parameters().begin());
  to.set_input_stats(from.input_stats());
}

// RMSprop or Adam behind one face.
class Optimizer {
 public:
  Optimizer(std::size_t size, const TrainerConfig& c, double lr) {
    if (c.adam) {
      AdamConfig a;
      a.lr = lr;
      a.eps = 1e-5;
      adam_.emplace(size, a);
    } else {
      RmsPropConfig r;
      r.lr = lr;
      r.warmup_steps = c.rmsprop_warmup;
      rms_.emplace(size, r);
    }
  }
  void set_lr(double lr) {
    if (adam_) adam_->set_lr(lr);
    if (rms_) rms_->set_lr(lr);
  }
  void step(std::span<float> params, std::span<const float> grads) {
    if (adam_) adam_->step(params, grads);
    if (rms_) rms_->step(params, grads);
  }

 private:
  std::optional<Adam<float>> adam_;
  std::optional<RmsProp<float>> rms_;
};

// One environment with its noise, its job stream and the bookkeeping of its current episode.
struct EnvSlot {
  sim::Environment env;
  Rng rng;
  double episode_reward = 0.0;
  bool episode_start = true;
  int step_limit = 0;      // The episode is cut (truncated) when the cell's step reaches this.
  bool stagger = false;    // The first, shortened episode: its cut is not counted as an episode.
  EnvSlot(const sim::CellParams& params, std::uint64_t seed) : env(params), rng(seed) {}
};

// Networks a rollout worker evaluates; copies of the trained ones.
struct WorkerNets {
  Actor<float> gripper;
  Actor<float> welder;
  Critic<float> critic;
};

// Statistics of one network's update over a mini-batch.
struct UpdateStats {
  double policy_loss = 0.0;
  double entropy = 0.0;
  double approx_kl = 0.0;
  double clip_fraction = 0.0;
  double grad_norm = 0.0;
  double value_loss = 0.0;
  bool skipped = false;  // The approx KL was over the limit: no step was taken.
};

// The sampled policy for validation: the model's actors with Gaussian noise of their own std, seeded
// by the job so that a result does not depend on which thread ran which job.
class SampledController final : public sim::Controller {
 public:
  explicit SampledController(const Model& model) : runtime_(model) {
    for (std::size_t a = 0; a < sim::kAgentCount; ++a) {
      const char* name = a == sim::kGripper ? kGripperActor : kWelderActor;
      agents_[a] = runtime_.add_agent(name);
      for (const auto& record : model.actors) {
        if (record.name != name) continue;
        // The raw log std is the last entry of the flat layout (networks.hpp), clamped as the head does.
        const double raw = static_cast<double>(record.parameters.back());
        std_[a] = std::exp(std::clamp(raw, record.config.log_std_min, record.config.log_std_max));
      }
    }
  }
  std::string name() const override { return "sampled"; }
  void reset(const sim::CellParams&, const sim::Job& job, const sim::CellState&) override {
    runtime_.reset_all();
    std::uint64_t seed = job.size();
    for (const auto& plate : job.plates()) seed = sim::derive_seed(seed, std::bit_cast<std::uint64_t>(plate.y), 0);
    rng_ = Rng(seed);
  }
  void decide(const sim::CellParams& params, const sim::Job& job, const sim::CellState& state,
              sim::Actions& actions) noexcept override {
    for (std::size_t a = 0; a < sim::kAgentCount; ++a) {
      const std::span<float> obs = a == sim::kGripper ? std::span<float>(g_obs_) : std::span<float>(w_obs_);
      sim::build_observation(params, job, state, a, obs);
      float mean = 0.0f;
      const bool ok = runtime_.act(agents_[a], obs, std::span<float>(&mean, 1)) == ActStatus::ok;
      actions[a] = ok ? static_cast<double>(mean) + std_[a] * rng_.normal() : 0.0;
    }
    (void)sim::shield_actions(params, job, state, actions);
  }

 private:
  ActorRuntime runtime_;
  std::array<AgentId, sim::kAgentCount> agents_{};
  std::array<double, sim::kAgentCount> std_{};
  std::array<float, sim::kGripperObservationSize> g_obs_{};
  std::array<float, sim::kWelderObservationSize> w_obs_{};
  Rng rng_{0};
};

std::int64_t run_iterations(const TrainerConfig& c) {
  const std::int64_t per = static_cast<std::int64_t>(c.envs) * c.rollout_steps;
  return (c.total_steps + per - 1) / per;
}

}  // namespace

void TrainerConfig::validate() const {
  detail::validate_run_settings(
      "trainer", {min_plates, max_plates, envs, total_steps, threads, eval_every, eval_jobs});
  auto fail = [](const std::string& what) { throw std::invalid_argument("trainer: " + what); };
  if (chunk_length < 1) fail("chunk_length must be at least 1");
  if (rollout_steps < chunk_length || rollout_steps % chunk_length != 0) {
    fail("rollout_steps must be a positive multiple of chunk_length");
  }
  if (ppo_epochs < 1 || mini_batches < 1) fail("ppo_epochs and mini_batches must be at least 1");
  if (!(clip_eps > 0.0 && clip_eps < 1.0)) fail("clip_eps must be in (0, 1)");
  if (anneal_log_std_to && !std::isfinite(*anneal_log_std_to)) fail("anneal_log_std_to must be finite");
  if (!(anneal_from >= 0.0 && anneal_from < 1.0)) fail("anneal_from must be in [0, 1)");
  if (!(gamma > 0.0 && gamma <= 1.0) || !(gae_lambda >= 0.0 && gae_lambda <= 1.0))
    fail("gamma/gae_lambda out of range");
  if (!(actor_lr > 0.0) || !(critic_lr > 0.0)) fail("learning rates must be positive");
  if (!(final_lr_fraction >= 0.0 && final_lr_fraction <= 1.0)) fail("final_lr_fraction must be in [0, 1]");
  if (!(max_grad_norm > 0.0)) fail("max_grad_norm must be positive");
  if (!(entropy_coef >= 0.0)) fail("entropy_coef must be non-negative");
  if (hidden < 1 || hidden > 1024) fail("hidden must be 1..1024");
  if (imitation_iterations < 0) fail("imitation_iterations must be non-negative");
  if (rmsprop_warmup < 0) fail("rmsprop_warmup must be non-negative");
  if (!(target_kl >= 0.0) || !std::isfinite(target_kl)) fail("target_kl must be finite and non-negative");
  if (!(train_step_limit_factor >= 0.0) || !std::isfinite(train_step_limit_factor))
    fail("train_step_limit_factor must be finite and non-negative");
  if (!std::isfinite(log_std_init) || !std::isfinite(log_std_min) || log_std_init < log_std_min ||
      log_std_min >= 2.0)
    fail("log_std_init must be >= log_std_min, and log_std_min below 2 (the cap)");
  if (!(input_std_floor >= 0.0 && input_std_floor <= kMaxInputStdFloor))
    fail("input_std_floor must be in [0, 1e6]");
  for (const PlateStage& stage : curriculum) {
    if (stage.min_plates < 1 || stage.max_plates < stage.min_plates || stage.max_plates > sim::kMaxPlates)
      fail("curriculum stages must be A-B, 1 <= A <= B <= 32");
  }
  if (curriculum.size() > static_cast<std::size_t>(run_iterations(*this)))
    fail("curriculum has more stages than the run has iterations");
}

struct MappoTrainer::Impl {
  TrainerConfig config;
  sim::CellParams params;
  Actor<float> gripper;
  Actor<float> welder;
  Critic<float> critic;
  ValueNorm value_norm;
  Optimizer gripper_opt;
  Optimizer welder_opt;
  Optimizer critic_opt;
  LinearLrSchedule actor_lr;
  LinearLrSchedule critic_lr;
  Rng shuffle_rng;
  std::vector<EnvSlot> envs;
  std::vector<WorkerNets> workers;
  std::vector<sim::Job> validation_jobs;
  detail::BestModel best{Model{}};
  int iteration = 0;
  std::int64_t env_steps = 0;
  Index hidden_dim = 0;
  std::size_t stage = 0;  // Current curriculum stage.

  // Hidden states carried across iterations: gripper H x E, welders H x 4E, critic H x E.
  Matf carry_g, carry_w, carry_c;

  // Rollout buffer, E environments x T steps. Gripper and critic column e*T + t; welder column
  // (e*4 + w)*T + t. Hidden states are the ones entering the step, before an episode-start reset.
  Matf obs_g, obs_w, state, h_g, h_w, h_c;
  Vecf start_g, start_w, act_g, act_w, logp_g, logp_w, reward;
  Vecf teach_g, teach_w;  // the teacher's actions, filled while imitating
  std::vector<std::uint8_t> ends;  // StepEnd of every step
  // 5 x E*T normalised values and masks; 5 x E*T values of the states cut by the time limit (return
  // units, read where ends says kTruncated); 5 x E bootstrap values after the last step (return units).
  Matf values, active, trunc_values, boot;
  Matf advantages, returns;   // 5 x E*T
  std::vector<std::vector<EpisodeRecord>> finished;  // per worker
  std::vector<int> resets;                           // per worker, this iteration

  Impl(const TrainerConfig& c, const sim::CellParams& p)
      : config(c),
        params(p),
        gripper(actor_config(c, kObsG), sim::derive_seed(c.seed, 1, 0)),
        welder(actor_config(c, kObsW), sim::derive_seed(c.seed, 2, 0)),
        critic(critic_config(c), sim::derive_seed(c.seed, 3, 0)),
        value_norm(ValueNormConfig{}),
        gripper_opt(gripper.parameters().size(), c, c.actor_lr),
        welder_opt(welder.parameters().size(), c, c.actor_lr),
        critic_opt(critic.parameters().size(), c, c.critic_lr),
        actor_lr(c.actor_lr, c.actor_lr * c.final_lr_fraction,
                 std::max<std::int64_t>(1, total_iterations_of(c))),
        critic_lr(c.critic_lr, c.critic_lr * c.final_lr_fraction,
                  std::max<std::int64_t>(1, total_iterations_of(c))),
        shuffle_rng(sim::derive_seed(c.seed, 4, 0)) {
    const auto E = static_cast<Index>(c.envs);
    const auto T = static_cast<Index>(c.rollout_steps);
    for (Index e = 0; e < E; ++e) {
      envs.emplace_back(params, sim::derive_seed(c.seed, 5, static_cast<std::uint64_t>(e)));
      EnvSlot& slot = envs.back();
      new_episode(slot);
      // Staggered starts: env e's first episode is cut at (e+1)/E of its limit, so that the envs do
      // not all reset together (and, with long jobs, all time out in the same rollout) ever after.
      if (c.stagger_resets && e + 1 < E) {
        slot.step_limit = std::max<int>(1, static_cast<int>(static_cast<std::int64_t>(slot.step_limit) * (e + 1) / E));
        slot.stagger = true;
      }
    }
    const unsigned worker_count = std::min<unsigned>(c.threads, static_cast<unsigned>(c.envs));
    for (unsigned w = 0; w < worker_count; ++w) {
      workers.push_back(WorkerNets{Actor<float>(actor_config(c, kObsG), 0),
                                   Actor<float>(actor_config(c, kObsW), 0),
                                   Critic<float>(critic_config(c), 0)});
    }
    finished.resize(worker_count);
    resets.assign(worker_count, 0);
    sync_workers();
    hidden_dim = gripper.hidden_dim();
    carry_g = Matf::Zero(hidden_dim, E);
    carry_w = Matf::Zero(hidden_dim, kWelders * E);
    carry_c = Matf::Zero(critic.trunk().hidden_dim(), E);
    obs_g.resize(kObsG, E * T);
    obs_w.resize(kObsW, kWelders * E * T);
    state.resize(kState, E * T);
    h_g.resize(hidden_dim, E * T);
    h_w.resize(hidden_dim, kWelders * E * T);
    h_c.resize(critic.trunk().hidden_dim(), E * T);
    start_g.resize(E * T);
    start_w.resize(kWelders * E * T);
    act_g.resize(E * T);
    act_w.resize(kWelders * E * T);
    logp_g.resize(E * T);
    logp_w.resize(kWelders * E * T);
    teach_g.setZero(E * T);
    teach_w.setZero(kWelders * E * T);
    reward.resize(E * T);
    ends.assign(static_cast<std::size_t>(E * T), 0);
    values.resize(kAgents, E * T);
    active.resize(kAgents, E * T);
    trunc_values.setZero(kAgents, E * T);
    boot.resize(kAgents, E);
    enter_stage(0);
    best.reset(snapshot());
  }

  static std::int64_t total_iterations_of(const TrainerConfig& c) { return run_iterations(c); }

  // The curriculum stage of a 1-based iteration: equal shares of the run.
  [[nodiscard]] std::size_t stage_of(int it) const noexcept {
    const auto stages = static_cast<std::int64_t>(config.curriculum.size());
    if (stages == 0) return 0;
    const std::int64_t total = std::max<std::int64_t>(1, total_iterations_of(config));
    return static_cast<std::size_t>(std::min(stages - 1, (std::max(it, 1) - 1) * stages / total));
  }

  [[nodiscard]] PlateStage plates_of(std::size_t s) const noexcept {
    if (config.curriculum.empty()) return {config.min_plates, config.max_plates};
    return config.curriculum[s];
  }

  void enter_stage(std::size_t s) {
    stage = s;
    const PlateStage p = plates_of(s);
    validation_jobs = sim::standard_jobs(params, p.min_plates, p.max_plates, config.eval_jobs,
                                         sim::derive_seed(config.seed, 0x7a11d, s));
  }

  // The training cut of a job: factor x LB, below the cell's own limit so that the cut comes first.
  [[nodiscard]] int step_limit_of(const sim::Environment& env) const noexcept {
    if (!(config.train_step_limit_factor > 0.0)) return params.max_steps;
    const double cut = std::ceil(config.train_step_limit_factor * env.lower_bound());
    return static_cast<int>(std::clamp(cut, 1.0, static_cast<double>(params.max_steps - 1)));
  }

  void new_episode(EnvSlot& slot) {
    const PlateStage p = plates_of(stage);
    slot.env.reset(detail::random_training_job(params, p.min_plates, p.max_plates, slot.rng));
    slot.episode_reward = 0.0;
    slot.episode_start = true;
    slot.step_limit = step_limit_of(slot.env);
    slot.stagger = false;
  }

  // Every head's value (return units) at env's state, advancing a 1-column critic hidden state.
  struct ValueProbe {
    Critic<float>* critic;
    const ValueNorm* norm;
    Matf hidden;
    float start;
    Matf state = Matf(kState, 1);
    std::array<float, sim::kAgentCount> operator()(const sim::Environment& env) {
      env.global_state(std::span<float>(state.col(0).data(), kState));
      const Vecf st = Vecf::Constant(1, start);
      const auto& f = critic->forward(state, hidden, st, 1);
      hidden = f.last_hidden;
      start = 0.0f;
      const Matf v = norm != nullptr ? norm->denormalize(f.values) : f.values;
      std::array<float, sim::kAgentCount> out{};
      for (Index a = 0; a < kAgents; ++a) out[static_cast<std::size_t>(a)] = v(a, 0);
      return out;
    }
  };

  // Bootstrap values (return units) of every agent at env e's current state (bootstrap.hpp).
  std::array<float, sim::kAgentCount> bootstrap_of(WorkerNets& nets, Index e, bool episode_start) {
    ValueProbe probe{&nets.critic, config.value_norm ? &value_norm : nullptr, carry_c.col(e),
                     episode_start ? 1.0f : 0.0f};
    return bootstrap_values(envs[static_cast<std::size_t>(e)].env, static_cast<float>(config.gamma), probe);
  }

  void sync_workers() {
    for (auto& w : workers) {
      copy_network(gripper, w.gripper);
      copy_network(welder, w.welder);
      copy_network(critic, w.critic);
    }
  }

  Model snapshot() const {
    Model m;
    m.obs_layout_version = static_cast<std::uint32_t>(sim::kObservationLayoutVersion);
    m.actors.push_back(make_actor_record(kGripperActor, gripper));
    m.actors.push_back(make_actor_record(kWelderActor, welder));
    m.critic = make_critic_record(critic, config.value_norm ? &value_norm : nullptr);
    return m;
  }

  // Steps environments [e0, e1) for T steps with worker w's networks.
  void collect(unsigned w, Index e0, Index e1) {
    WorkerNets& nets = workers[w];
    const Index B = e1 - e0;
    const auto T = static_cast<Index>(config.rollout_steps);
    Matf gobs(kObsG, B), wobs(kObsW, kWelders * B), sobs(kState, B), step_values(kAgents, B);
    Vecf gstart(B), wstart(kWelders * B);
    const float g_std = std::exp(nets.gripper.head().log_std()(0));
    const float w_std = std::exp(nets.welder.head().log_std()(0));
    const float g_log_std = nets.gripper.head().log_std()(0);
    const float w_log_std = nets.welder.head().log_std()(0);
    const float half_log_2pi = static_cast<float>(0.5 * std::log(2.0 * std::numbers::pi));
    sim::Actions actions{};
    sim::Actions teacher_actions{};
    sim::LowestFirstPolicy teacher;
    const bool imitating = is_imitating();
    // DAgger: the teacher drives a share of the steps that falls linearly from all to none over the
    // first half; in the second half the student drives alone and learns the teacher's way out of
    // the states its own mistakes lead to.
    const double teacher_share =
        imitating ? std::max(0.0, 1.0 - 2.0 * static_cast<double>(iteration - 1) / config.imitation_iterations)
                  : 0.0;
    for (Index t = 0; t < T; ++t) {
      for (Index b = 0; b < B; ++b) {
        const Index e = e0 + b;
        const EnvSlot& slot = envs[static_cast<std::size_t>(e)];
        const Index col = e * T + t;
        slot.env.observe(sim::kGripper, std::span<float>(gobs.col(b).data(), kObsG));
        slot.env.global_state(std::span<float>(sobs.col(b).data(), kState));
        for (Index k = 0; k < kWelders; ++k) {
          slot.env.observe(static_cast<std::size_t>(k + 1),
                           std::span<float>(wobs.col(b * kWelders + k).data(), kObsW));
          wstart(b * kWelders + k) = slot.episode_start ? 1.0f : 0.0f;
        }
        gstart(b) = slot.episode_start ? 1.0f : 0.0f;
        obs_g.col(col) = gobs.col(b);
        state.col(col) = sobs.col(b);
        start_g(col) = gstart(b);
        if (hidden_dim > 0) {
          h_g.col(col) = carry_g.col(e);
          h_c.col(col) = carry_c.col(e);
        }
        for (Index k = 0; k < kWelders; ++k) {
          const Index wcol = (e * kWelders + k) * T + t;
          obs_w.col(wcol) = wobs.col(b * kWelders + k);
          start_w(wcol) = gstart(b);
          if (hidden_dim > 0) h_w.col(wcol) = carry_w.col(e * kWelders + k);
        }
      }
      const auto& gf = nets.gripper.forward(gobs, carry_g.middleCols(e0, B), gstart, B);
      const auto& wf =
          nets.welder.forward(wobs, carry_w.middleCols(e0 * kWelders, kWelders * B), wstart, kWelders * B);
      const auto& cf = nets.critic.forward(sobs, carry_c.middleCols(e0, B), gstart, B);
      step_values = cf.values;  // A copy: a truncation's bootstrap below runs the critic again.
      if (hidden_dim > 0) {
        carry_g.middleCols(e0, B) = gf.last_hidden;
        carry_w.middleCols(e0 * kWelders, kWelders * B) = wf.last_hidden;
        carry_c.middleCols(e0, B) = cf.last_hidden;
      }
      for (Index b = 0; b < B; ++b) {
        const Index e = e0 + b;
        EnvSlot& slot = envs[static_cast<std::size_t>(e)];
        const Index col = e * T + t;
        const auto mask = slot.env.active_mask();
        for (Index a = 0; a < kAgents; ++a) active(a, col) = mask[static_cast<std::size_t>(a)];
        // While imitating, every other environment runs the student's mean actions, as it will be
        // run in use, so that the places where the deterministic policy stalls are visited and labelled.
        const float noise_scale = imitating && e % 2 == 0 ? 0.0f : 1.0f;
        values.col(col) = step_values.col(b);
        {
          const float noise = static_cast<float>(slot.rng.normal()) * noise_scale;
          const float a = gf.mean(0, b) + g_std * noise;
          act_g(col) = a;
          logp_g(col) = -0.5f * noise * noise - g_log_std - half_log_2pi;
          actions[sim::kGripper] = static_cast<double>(a);
        }
        for (Index k = 0; k < kWelders; ++k) {
          const Index wcol = (e * kWelders + k) * T + t;
          const float noise = static_cast<float>(slot.rng.normal()) * noise_scale;
          const float a = wf.mean(0, b * kWelders + k) + w_std * noise;
          act_w(wcol) = a;
          logp_w(wcol) = -0.5f * noise * noise - w_log_std - half_log_2pi;
          actions[static_cast<std::size_t>(k + 1)] = static_cast<double>(a);
        }
        if (imitating) {
          teacher.decide(params, slot.env.job(), slot.env.state(), teacher_actions);
          teach_g(col) = static_cast<float>(teacher_actions[sim::kGripper]);
          for (Index k = 0; k < kWelders; ++k)
            teach_w((e * kWelders + k) * T + t) = static_cast<float>(teacher_actions[static_cast<std::size_t>(k + 1)]);
          if (slot.rng.uniform() < teacher_share) actions = teacher_actions;
        }
        // The environment runs the shielded actions; the policy is judged on what it sampled.
        (void)sim::shield_actions(params, slot.env.job(), slot.env.state(), actions);
        const sim::StepResult r = slot.env.step(actions);
        reward(col) = static_cast<float>(r.team_reward);
        slot.episode_reward += r.team_reward;
        slot.episode_start = false;
        auto& end = ends[static_cast<std::size_t>(col)];
        end = static_cast<std::uint8_t>(StepEnd::kNone);
        if (r.done) {
          // The cell's own step limit stays terminal: the critic sees the step count in its state.
          end = static_cast<std::uint8_t>(StepEnd::kTerminal);
          const sim::EpisodeResult res = slot.env.result();
          finished[w].push_back({slot.env.job().size(), res.success,
                                 res.success ? res.makespan_steps : params.max_steps, res.lb_steps,
                                 slot.episode_reward, false});
          new_episode(slot);
          ++resets[w];
        } else if (slot.env.state().step >= slot.step_limit) {
          // The training time limit: the episode is cut, and the cut state's value (the carry now
          // holds the critic's hidden state entering it) stands for what would have followed.
          end = static_cast<std::uint8_t>(StepEnd::kTruncated);
          const auto v = bootstrap_of(nets, e, false);
          for (Index a = 0; a < kAgents; ++a) trunc_values(a, col) = v[static_cast<std::size_t>(a)];
          if (!slot.stagger) {
            const sim::EpisodeResult res = slot.env.result();
            finished[w].push_back({slot.env.job().size(), false, res.makespan_steps, res.lb_steps,
                                   slot.episode_reward, true});
          }
          new_episode(slot);
          ++resets[w];
        }
      }
    }
    // Bootstrap values of the states after the last step (the carry stays as it is).
    for (Index b = 0; b < B; ++b) {
      const Index e = e0 + b;
      const auto v = bootstrap_of(nets, e, envs[static_cast<std::size_t>(e)].episode_start);
      for (Index a = 0; a < kAgents; ++a) boot(a, e) = v[static_cast<std::size_t>(a)];
    }
  }

  void compute_advantages() {
    const auto E = static_cast<Index>(config.envs);
    const auto T = static_cast<Index>(config.rollout_steps);
    const Matf v = config.value_norm ? value_norm.denormalize(values) : values;
    advantages.resize(kAgents, E * T);
    returns.resize(kAgents, E * T);
    const auto gamma = static_cast<float>(config.gamma);
    const auto lambda = static_cast<float>(config.gae_lambda);
    // GAE over each agent's own decisions (advantage.hpp), one environment's T steps at a time.
    Vecf r_row(T), v_row(T), a_row(T), t_row(T), adv_row(T), ret_row(T);
    for (Index e = 0; e < E; ++e) {
      const auto steps = static_cast<std::size_t>(T);
      const std::span<const std::uint8_t> step_ends(ends.data() + e * T, steps);
      r_row = reward.segment(e * T, T);
      for (Index a = 0; a < kAgents; ++a) {
        v_row = v.row(a).segment(e * T, T).transpose();
        a_row = active.row(a).segment(e * T, T).transpose();
        t_row = trunc_values.row(a).segment(e * T, T).transpose();
        compute_gae({r_row.data(), steps}, {v_row.data(), steps}, step_ends, {t_row.data(), steps},
                    {a_row.data(), steps}, boot(a, e), gamma, lambda, {adv_row.data(), steps},
                    {ret_row.data(), steps});
        advantages.row(a).segment(e * T, T) = adv_row.transpose();
        returns.row(a).segment(e * T, T) = ret_row.transpose();
      }
    }
    // Advantages are normalised over the active samples only (masked steps do not count).
    double sum = 0.0, sum_sq = 0.0, n = 0.0;
    for (Index j = 0; j < advantages.cols(); ++j) {
      for (Index a = 0; a < kAgents; ++a) {
        if (active(a, j) == 0.0f) continue;
        const auto x = static_cast<double>(advantages(a, j));
        sum += x;
        sum_sq += x * x;
        n += 1.0;
      }
    }
    const double mean = n > 0 ? sum / n : 0.0;
    const double sd = n > 1 ? std::sqrt(std::max(sum_sq / n - mean * mean, 0.0)) : 1.0;
    advantages = ((advantages.array() - static_cast<float>(mean)) / static_cast<float>(sd + 1e-5)).matrix();
    if (config.value_norm) {
      value_norm.update(returns, &active);
      returns = value_norm.normalize(returns);
    }
  }

  // One PPO step of an actor on chunks (sequence, chunk index) of its buffer.
  // While imitating (teach set) the chunk's actions are the teacher's and the step is behaviour cloning.
  UpdateStats update_actor(Actor<float>& net, Optimizer& opt, const Matf& obs, const Matf& h,
                           const Vecf& start, const Vecf& act, const Vecf& logp, bool is_welder,
                           const std::vector<std::pair<Index, Index>>& chunks, const Vecf* teach,
                           double kl_limit) {
    const auto T = static_cast<Index>(config.rollout_steps);
    const auto L = static_cast<Index>(config.chunk_length);
    const auto B = static_cast<Index>(chunks.size());
    const Index N = L * B;
    Matf x(obs.rows(), N), h0(h.rows(), B), a(1, N);
    Vecf st(N), old(N), adv(N), mask(N);
    for (Index b = 0; b < B; ++b) {
      const auto [seq, chunk] = chunks[static_cast<std::size_t>(b)];
      const Index first = seq * T + chunk * L;
      if (h.rows() > 0) h0.col(b) = h.col(first);
      const Index agent = is_welder ? 1 + seq % kWelders : 0;
      const Index env = is_welder ? seq / kWelders : seq;
      for (Index t = 0; t < L; ++t) {
        const Index src = first + t;
        const Index dst = t * B + b;
        const Index env_col = env * T + chunk * L + t;
        x.col(dst) = obs.col(src);
        a(0, dst) = teach != nullptr ? (*teach)(src) : act(src);
        st(dst) = start(src);
        old(dst) = logp(src);
        adv(dst) = advantages(agent, env_col);
        mask(dst) = active(agent, env_col);
      }
    }
    net.zero_grad();
    const auto& forward = net.forward(x, h0, st, B);
    if (teach != nullptr) return imitate(net, opt, forward.mean, a, mask);
    const Vecf lp = net.log_prob(a);
    const Vecf entropy = Vecf::Constant(N, net.entropy());
    const auto loss = ppo_actor_loss<float>(lp, old, adv, entropy, mask, static_cast<float>(config.clip_eps),
                                            static_cast<float>(config.entropy_coef));
    UpdateStats s;
    s.policy_loss = static_cast<double>(loss.policy_loss);
    s.entropy = static_cast<double>(loss.entropy);
    s.approx_kl = static_cast<double>(loss.approx_kl);
    s.clip_fraction = static_cast<double>(loss.clip_fraction);
    // Early stop (as Stable-Baselines3): the policy has already moved this far from the one that
    // collected the data, so this mini-batch takes no step and the epochs end.
    if (s.approx_kl > kl_limit) {
      s.skipped = true;
      return s;
    }
    net.backward(a, loss.d_log_prob, loss.d_entropy);
    s.grad_norm =
        static_cast<double>(clip_grad_norm<float>(net.gradients(), static_cast<float>(config.max_grad_norm)));
    opt.step(net.parameters(), net.gradients());
    return s;
  }

  // Behaviour cloning on the last forward: maximise the log-likelihood of the teacher's actions on the
  // active samples. The log std keeps its value (its gradient is dropped), so the step fits the means
  // only, a least-squares fit, and PPO later starts with the exploration it was configured with.
  UpdateStats imitate(Actor<float>& net, Optimizer& opt, const Matf& mean, const Matf& teacher,
                      const Vecf& mask) {
    const float count = std::max(mask.sum(), 1.0f);
    const Vecf d_log_prob = -mask / count;
    net.backward(teacher, d_log_prob, Vecf::Zero(mask.size()));
    // The head's log std is the last action_dim entries of the flat layout (networks.hpp).
    auto grads = net.gradients();
    std::fill(grads.end() - net.action_dim(), grads.end(), 0.0f);
    UpdateStats s;
    s.grad_norm =
        static_cast<double>(clip_grad_norm<float>(net.gradients(), static_cast<float>(config.max_grad_norm)));
    opt.step(net.parameters(), net.gradients());
    s.policy_loss = static_cast<double>(((mean - teacher).array().square().colwise().sum().transpose() *
                                         mask.array()).sum() / count);
    return s;
  }

  [[nodiscard]] bool is_imitating() const noexcept { return iteration <= config.imitation_iterations; }

  UpdateStats update_critic(const std::vector<std::pair<Index, Index>>& chunks) {
    const auto T = static_cast<Index>(config.rollout_steps);
    const auto L = static_cast<Index>(config.chunk_length);
    const auto B = static_cast<Index>(chunks.size());
    const Index N = L * B;
    Matf x(kState, N), h0(h_c.rows(), B), old(kAgents, N), ret(kAgents, N), mask(kAgents, N);
    Vecf st(N);
    for (Index b = 0; b < B; ++b) {
      const auto [env, chunk] = chunks[static_cast<std::size_t>(b)];
      const Index first = env * T + chunk * L;
      if (h_c.rows() > 0) h0.col(b) = h_c.col(first);
      for (Index t = 0; t < L; ++t) {
        const Index src = first + t;
        const Index dst = t * B + b;
        x.col(dst) = state.col(src);
        st(dst) = start_g(src);
        old.col(dst) = values.col(src);
        ret.col(dst) = returns.col(src);
        mask.col(dst) = active.col(src);
      }
    }
    critic.zero_grad();
    const auto& f = critic.forward(x, h0, st, B);
    ValueLossConfig vc;
    vc.clip_eps = config.clip_eps;
    const auto loss = value_loss<float>(f.values, old, ret, mask, vc);
    critic.backward(loss.d_values);
    (void)clip_grad_norm<float>(critic.gradients(), static_cast<float>(config.max_grad_norm));
    critic_opt.step(critic.parameters(), critic.gradients());
    UpdateStats s;
    s.value_loss = static_cast<double>(loss.loss);
    return s;
  }

  void shuffle(std::vector<std::pair<Index, Index>>& v) {
    for (std::size_t i = v.size(); i > 1; --i) {
      const auto j = static_cast<std::size_t>(shuffle_rng.next_u64() % i);
      std::swap(v[i - 1], v[j]);
    }
  }

  static std::vector<std::pair<Index, Index>> part(const std::vector<std::pair<Index, Index>>& v, int m,
                                                   int parts) {
    const std::size_t n = v.size();
    const std::size_t lo = n * static_cast<std::size_t>(m) / static_cast<std::size_t>(parts);
    const std::size_t hi = n * static_cast<std::size_t>(m + 1) / static_cast<std::size_t>(parts);
    return {v.begin() + static_cast<std::ptrdiff_t>(lo), v.begin() + static_cast<std::ptrdiff_t>(hi)};
  }

  std::vector<sim::GroupStats> validate(const Model& model) const {
    return detail::validate_model(params, validation_jobs, model, config.threads);
  }

  std::vector<sim::GroupStats> validate_sampled(const Model& model) const {
    return sim::evaluate_jobs(
        params, validation_jobs, [&model] { return std::make_unique<SampledController>(model); },
        config.threads);
  }

  // The log std cap of TrainerConfig::anneal_log_std_to, applied to both actors before a rollout.
  void anneal_exploration() {
    if (!config.anneal_log_std_to) return;
    const double total = static_cast<double>(std::max<std::int64_t>(1, run_iterations(config)));
    const double p = static_cast<double>(iteration - 1) / total;
    if (p < config.anneal_from) return;
    if (!anneal_start) {
      anneal_start = {static_cast<double>(gripper.head().log_std()(0)), static_cast<double>(welder.head().log_std()(0))};
    }
    const double f = std::min(1.0, (p - config.anneal_from) / std::max(1e-9, 1.0 - config.anneal_from));
    const double to = std::max(*config.anneal_log_std_to, config.log_std_min);
    gripper.cap_log_std(anneal_start->first + f * (to - anneal_start->first));
    welder.cap_log_std(anneal_start->second + f * (to - anneal_start->second));
  }
  std::optional<std::pair<double, double>> anneal_start;  // the actors' log std when the anneal began

  IterationStats iterate() {
    const auto start_time = std::chrono::steady_clock::now();
    ++iteration;
    IterationStats stats;
    stats.iteration = iteration;
    const auto E = static_cast<Index>(config.envs);
    const auto T = static_cast<Index>(config.rollout_steps);
    const auto W = static_cast<Index>(workers.size());
    const bool imitating = is_imitating();
    stats.imitation = imitating;
    anneal_exploration();
    if (const std::size_t s = stage_of(iteration); s != stage) {
      enter_stage(s);
      best.restart(snapshot());  // The best model is the best on the new stage's jobs.
    }
    stats.stage = static_cast<int>(stage);

    for (auto& f : finished) f.clear();
    std::fill(resets.begin(), resets.end(), 0);
    parallel_for(config.threads, W,
                 [&](Index w) { collect(static_cast<unsigned>(w), E * w / W, E * (w + 1) / W); });
    env_steps += E * T;
    compute_advantages();

    const double lr_a = actor_lr.at(iteration - 1);
    const double lr_c = critic_lr.at(iteration - 1);
    gripper_opt.set_lr(lr_a);
    welder_opt.set_lr(lr_a);
    critic_opt.set_lr(lr_c);
    stats.actor_lr = lr_a;

    const Index C = T / static_cast<Index>(config.chunk_length);
    std::vector<std::pair<Index, Index>> g_chunks, w_chunks, c_chunks;
    for (Index e = 0; e < E; ++e) {
      for (Index c = 0; c < C; ++c) {
        g_chunks.emplace_back(e, c);
        c_chunks.emplace_back(e, c);
        for (Index k = 0; k < kWelders; ++k) w_chunks.emplace_back(e * kWelders + k, c);
      }
    }
    double count = 0.0;
    const double kl_limit =
        config.target_kl > 0.0 && !imitating ? config.target_kl : std::numeric_limits<double>::infinity();
    bool stop = false;
    for (int epoch = 0; epoch < config.ppo_epochs && !stop; ++epoch) {
      shuffle(g_chunks);
      shuffle(w_chunks);
      shuffle(c_chunks);
      for (int m = 0; m < config.mini_batches && !stop; ++m) {
        UpdateStats g, w, c;
        // The three networks are independent: the welders' (4x the data) on one thread.
        parallel_for(config.threads, 2, [&](Index job) {
          if (job == 0) {
            w = update_actor(welder, welder_opt, obs_w, h_w, start_w, act_w, logp_w, true,
                             part(w_chunks, m, config.mini_batches), imitating ? &teach_w : nullptr, kl_limit);
          } else {
            g = update_actor(gripper, gripper_opt, obs_g, h_g, start_g, act_g, logp_g, false,
                             part(g_chunks, m, config.mini_batches), imitating ? &teach_g : nullptr, kl_limit);
            c = update_critic(part(c_chunks, m, config.mini_batches));
          }
        });
        stats.policy_loss += 0.5 * (g.policy_loss + w.policy_loss);
        stats.entropy += 0.5 * (g.entropy + w.entropy);
        stats.approx_kl += 0.5 * (g.approx_kl + w.approx_kl);
        stats.clip_fraction += 0.5 * (g.clip_fraction + w.clip_fraction);
        stats.grad_norm += 0.5 * (g.grad_norm + w.grad_norm);
        stats.value_loss += c.value_loss;
        count += 1.0;
        if (g.skipped || w.skipped) {
          stop = true;
          stats.kl_stopped = true;
        } else {
          ++stats.updates;
        }
      }
    }
    stats.log_std = 0.5 * static_cast<double>(gripper.head().log_std()(0) + welder.head().log_std()(0));
    stats.policy_loss /= count;
    stats.entropy /= count;
    stats.approx_kl /= count;
    stats.clip_fraction /= count;
    stats.grad_norm /= count;
    stats.value_loss /= count;

    // Input statistics move only between iterations, so that old and new log-probs agree.
    gripper.update_input_stats(obs_g);
    welder.update_input_stats(obs_w);
    critic.update_input_stats(state);
    sync_workers();

    detail::summarize_episodes(finished, stats);
    for (const int r : resets) stats.resets += r;
    stats.env_steps = env_steps;

    best.after_iteration(
        iteration, finished_run(), config.eval_every, [this] { return snapshot(); },
        [this](const Model& m) { return validate(m); }, stats);
    if (stats.evaluated && config.eval_sampled) {
      const detail::ValidationScore v = detail::score(validate_sampled(snapshot()));
      stats.eval_sampled_success_rate = v.success_rate;
      stats.eval_sampled_makespan_over_lb = v.makespan_over_lb;
    }
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start_time).count();
    stats.steps_per_second = static_cast<double>(E * T) / seconds;
    return stats;
  }

  [[nodiscard]] bool finished_run() const noexcept { return iteration >= total_iterations_of(config); }
};

MappoTrainer::MappoTrainer(const TrainerConfig& config, const sim::CellParams& params) {
  config.validate();
  params.validate();
  impl_ = std::make_unique<Impl>(config, params);
}

MappoTrainer::~MappoTrainer() = default;

void MappoTrainer::load(const Model& model) {
  Impl& impl = *impl_;
  if (model.obs_layout_version != static_cast<std::uint32_t>(sim::kObservationLayoutVersion)) {
    throw ModelError("the model was trained on observation layout " + std::to_string(model.obs_layout_version) +
                     ", training continues only from layout " + std::to_string(sim::kObservationLayoutVersion));
  }
  auto take_actor = [&](const char* name, Actor<float>& into) {
    for (const auto& record : model.actors) {
      if (record.name != name) continue;
      Actor<float> loaded = make_actor<float>(record);
      if (loaded.parameters().size() != into.parameters().size() ||
          loaded.config().trunk.recurrent != into.config().trunk.recurrent) {
        throw ModelError(std::string("actor '") + name +
                         "' has another shape than this training configuration");
      }
      into = std::move(loaded);
      return;
    }
    throw ModelError(std::string("model has no actor named '") + name + "'");
  };
  take_actor(kGripperActor, impl.gripper);
  take_actor(kWelderActor, impl.welder);
  if (!model.critic) throw ModelError("model has no critic to continue training from");
  Critic<float> critic = make_critic<float>(*model.critic);
  if (critic.parameters().size() != impl.critic.parameters().size()) {
    throw ModelError("critic has another shape than this training configuration");
  }
  impl.critic = std::move(critic);
  if (model.critic->value_norm) impl.value_norm = ValueNorm(*model.critic->value_norm);
  impl.sync_workers();
  impl.best.reset(impl.snapshot());
}

IterationStats MappoTrainer::iterate() {
  return impl_->iterate();
}
bool MappoTrainer::finished() const noexcept {
  return impl_->finished_run();
}
int MappoTrainer::total_iterations() const noexcept {
  return static_cast<int>(Impl::total_iterations_of(impl_->config));
}
Model MappoTrainer::model() const {
  return impl_->snapshot();
}
const Model& MappoTrainer::best_model() const noexcept {
  return impl_->best.best();
}
std::vector<sim::GroupStats> MappoTrainer::validate(const Model& model) const {
  return impl_->validate(model);
}
std::vector<sim::GroupStats> MappoTrainer::validate_sampled(const Model& model) const {
  return impl_->validate_sampled(model);
}

}  // namespace hbeam::policy
