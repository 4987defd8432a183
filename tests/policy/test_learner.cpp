// The learner's defects of issue #15, one test each: truncation bootstraps and a terminal does not,
// a masked agent is bootstrapped with trained heads, RMSprop's warm-up and Adam's bias correction, the
// input normaliser's floor, the log std's start and floor, the approx-KL early stop, the training
// time limit with staggered resets, the curriculum and the sampled policy's validation.

#include <gtest/gtest.h>

#include <array>
#include <bit>
#include <cmath>
#include <filesystem>
#include <optional>
#include <vector>

#include "hbeam/policy/actor_runtime.hpp"
#include "hbeam/policy/advantage.hpp"
#include "hbeam/policy/bootstrap.hpp"
#include "hbeam/policy/learned_controller.hpp"
#include "hbeam/policy/mappo_trainer.hpp"
#include "hbeam/policy/model_file.hpp"
#include "hbeam/policy/networks.hpp"
#include "hbeam/policy/optimizers.hpp"
#include "hbeam/sim/controller.hpp"
#include "hbeam/sim/environment.hpp"
#include "hbeam/sim/job_generator.hpp"
#include "hbeam/sim/lowest_first_policy.hpp"
#include "model_fixture.hpp"

namespace hbeam::policy {
namespace {

constexpr auto kNone = static_cast<std::uint8_t>(StepEnd::kNone);
constexpr auto kTerminal = static_cast<std::uint8_t>(StepEnd::kTerminal);
constexpr auto kTruncated = static_cast<std::uint8_t>(StepEnd::kTruncated);

// ---------------------------------------------------------------------------- GAE: truncation

TEST(GaeTruncation, ATruncatedStepBootstrapsItsStateAndATerminalOneDoesNot) {
  // gamma 0.5, lambda 1; the episode ends after step 1, the next starts at step 2 (value 50, reward
  // 100, a trap for leaks). Cut by the time limit with the cut state's value 6: step 1's advantage is
  // 2 + 0.5 * 6 - 1 = 4 and step 0's 1 + 0.5 * 1 - 1 + 0.5 * 4 = 2.5. A terminal end gives 1 and 1.
  const std::vector<float> r{1, 2, 100};
  const std::vector<float> v{1, 1, 50};
  const std::vector<float> cut{0, 6, 0};
  const std::vector<float> active{1, 1, 1};
  std::vector<float> adv(3), ret(3);
  compute_gae(r, v, std::vector<std::uint8_t>{kNone, kTruncated, kNone}, cut, active, 0.0f, 0.5f, 1.0f, adv, ret);
  EXPECT_FLOAT_EQ(adv[1], 4.0f);
  EXPECT_FLOAT_EQ(ret[1], 5.0f);
  EXPECT_FLOAT_EQ(adv[0], 2.5f);
  compute_gae(r, v, std::vector<std::uint8_t>{kNone, kTerminal, kNone}, cut, active, 0.0f, 0.5f, 1.0f, adv, ret);
  EXPECT_FLOAT_EQ(adv[1], 1.0f);
  EXPECT_FLOAT_EQ(adv[0], 1.0f);
}

TEST(GaeTruncation, ACutDuringMaskedStepsReachesTheLastDecision) {
  // Decision at step 0, masked steps 1 and 2, cut after step 2 (cut value 8): gamma 0.5 gives
  // A0 = 1 + 0.5 * 2 + 0.25 * 4 + 0.125 * 8 - 3 = 1.
  const std::vector<float> r{1, 2, 4, 100};
  const std::vector<float> v{3, 99, 99, 50};
  const std::vector<float> cut{0, 0, 8, 0};
  std::vector<float> adv(4), ret(4);
  compute_gae(r, v, std::vector<std::uint8_t>{kNone, kNone, kTruncated, kNone}, cut,
              std::vector<float>{1, 0, 0, 1}, 0.0f, 0.5f, 1.0f, adv, ret);
  EXPECT_FLOAT_EQ(adv[0], 1.0f);
}

// ---------------------------------------------------------------------------- bootstrap

// Steps a lowest-first run of a job until `want(mask)` holds at a state that is not the end.
std::optional<sim::Environment> run_until(const sim::CellParams& params, std::size_t plates, std::uint64_t seed,
                                          bool (*want)(const std::array<float, sim::kAgentCount>&)) {
  sim::Environment env(params);
  env.reset(sim::generate_job(plates, seed, params));
  sim::LowestFirstPolicy rule;
  rule.reset(params, env.job(), env.state());
  for (int t = 0; t < params.max_steps && !env.done(); ++t) {
    if (want(env.active_mask())) return env;
    sim::Actions a{};
    rule.decide(params, env.job(), env.state(), a);
    (void)env.step(a);
  }
  return std::nullopt;
}

bool some_masked_some_deciding(const std::array<float, sim::kAgentCount>& m) {
  float n = 0.0f;
  for (const float x : m) n += x;
  return n > 0.0f && n < static_cast<float>(sim::kAgentCount);
}

bool nobody_deciding(const std::array<float, sim::kAgentCount>& m) {
  for (const float x : m) {
    if (x != 0.0f) return false;
  }
  return true;
}

// A critic stand-in: trained heads (deciding agents) say 10 + agent, untrained ones (masked) 1000.
std::array<float, sim::kAgentCount> fake_heads(const sim::Environment& env) {
  const auto mask = env.active_mask();
  std::array<float, sim::kAgentCount> v{};
  for (std::size_t a = 0; a < sim::kAgentCount; ++a) v[a] = mask[a] != 0.0f ? 10.0f + static_cast<float>(a) : 1000.0f;
  return v;
}

TEST(Bootstrap, AMaskedAgentTakesTheHeadsOfThoseDecidingNotItsOwn) {
  // The old trainer read every agent's own head after the rollout's last step: 1000 for the masked.
  const sim::CellParams params;
  const auto env = run_until(params, 4, 11, some_masked_some_deciding);
  ASSERT_TRUE(env.has_value());
  const auto mask = env->active_mask();
  float sum = 0.0f, n = 0.0f;
  for (std::size_t a = 0; a < sim::kAgentCount; ++a) {
    if (mask[a] != 0.0f) {
      sum += 10.0f + static_cast<float>(a);
      n += 1.0f;
    }
  }
  int calls = 0;
  const auto b = bootstrap_values(*env, 0.9f, [&](const sim::Environment& e) {
    ++calls;
    return fake_heads(e);
  });
  EXPECT_EQ(calls, 1);
  for (std::size_t a = 0; a < sim::kAgentCount; ++a) {
    EXPECT_FLOAT_EQ(b[a], mask[a] != 0.0f ? 10.0f + static_cast<float>(a) : sum / n) << "agent " << a;
  }
}

TEST(Bootstrap, WhenNobodyDecidesTheForcedPathIsCountedToTheNextDecision) {
  const sim::CellParams params;
  const auto env = run_until(params, 4, 11, nobody_deciding);
  ASSERT_TRUE(env.has_value());
  const float gamma = 0.9f;
  // By hand: the environment drives everybody until somebody decides; rewards on the way, then the
  // deciding heads' mean there.
  sim::Environment copy = *env;
  float expected = 0.0f, discount = 1.0f;
  for (int k = 0; k < 5000; ++k) {
    const sim::StepResult r = copy.step(sim::Actions{});
    expected += discount * static_cast<float>(r.team_reward);
    discount *= gamma;
    if (r.done) break;
    const auto m = copy.active_mask();
    if (!nobody_deciding(m)) {
      float sum = 0.0f, n = 0.0f;
      for (std::size_t a = 0; a < sim::kAgentCount; ++a) {
        if (m[a] != 0.0f) {
          sum += 10.0f + static_cast<float>(a);
          n += 1.0f;
        }
      }
      expected += discount * sum / n;
      break;
    }
  }
  const auto b = bootstrap_values(*env, gamma, fake_heads);
  for (std::size_t a = 0; a < sim::kAgentCount; ++a) EXPECT_NEAR(b[a], expected, 1e-3f) << "agent " << a;
  EXPECT_LT(b[0], 900.0f);  // No untrained head anywhere in it.
}

// ---------------------------------------------------------------------------- optimisers

TEST(RmsPropWarmup, TheFirstStepsAreNotTenTimesTheLearningRate) {
  // v starts at 0 and is not debiased: the first step of torch's RMSprop is lr / sqrt(1 - alpha) =
  // 10 lr. With a warm-up of W steps, step t is lr min(1, t/W) g / (sqrt(1 - alpha^t) |g| + eps).
  RmsPropConfig cfg;
  cfg.lr = 0.01;
  cfg.warmup_steps = 100;
  RmsProp<double> opt(1, cfg);
  std::vector<double> p{0.0};
  const std::vector<double> g{0.5};
  for (int t = 1; t <= 200; ++t) {
    const double before = p[0];
    opt.step(p, g);
    const double expected = cfg.lr * std::min(1.0, t / 100.0) * 0.5 /
                            (std::sqrt(1.0 - std::pow(cfg.alpha, t)) * 0.5 + cfg.eps);
    ASSERT_NEAR(before - p[0], expected, 1e-12) << "step " << t;
    ASSERT_LE(before - p[0], 1.6 * cfg.lr) << "step " << t;
  }
  RmsPropConfig bad;
  bad.warmup_steps = -1;
  EXPECT_THROW(RmsProp<double>(1, bad), std::invalid_argument);
}

TEST(AdamBiasCorrection, AConstantGradientStepsExactlyTheLearningRateFromTheFirstStep) {
  // Bias-corrected, m_hat = g and v_hat = g^2 at every t for a constant g, so each step is
  // lr g / (|g| + eps); without the correction the first step would be lr 0.1 / sqrt(0.001) = 3.2 lr.
  AdamConfig cfg;
  cfg.lr = 0.01;
  Adam<double> opt(2, cfg);
  std::vector<double> p{0.0, 0.0};
  const std::vector<double> g{0.5, -2.0};
  for (int t = 1; t <= 50; ++t) {
    const std::vector<double> before = p;
    opt.step(p, g);
    ASSERT_NEAR(before[0] - p[0], cfg.lr * 0.5 / (0.5 + cfg.eps), 1e-12) << "step " << t;
    ASSERT_NEAR(before[1] - p[1], -cfg.lr * 2.0 / (2.0 + cfg.eps), 1e-12) << "step " << t;
  }
}

TEST(TrainerDefaults, ANewRunUsesTheFixedSettings) {
  const TrainerConfig c;
  EXPECT_TRUE(c.adam);
  EXPECT_EQ(c.entropy_coef, 0.01);
  EXPECT_EQ(c.log_std_init, 0.0);
  EXPECT_NEAR(std::exp(c.log_std_min), 0.1, 0.001);
  EXPECT_EQ(c.target_kl, 0.02);
  EXPECT_EQ(c.train_step_limit_factor, 3.0);
  EXPECT_TRUE(c.stagger_resets);
  EXPECT_EQ(c.input_std_floor, 1.0);
  EXPECT_GT(c.rmsprop_warmup, 0);
}

// ---------------------------------------------------------------------------- input normaliser

TrunkConfig small_trunk(double floor) {
  TrunkConfig t;
  t.input_dim = 3;
  t.hidden = {8};
  t.recurrent = false;
  t.rnn_hidden = 8;
  t.input_std_floor = floor;
  return t;
}

TEST(InputNormaliser, AFeatureThatNeverVariedIsNotAmplified) {
  // Feature 2 was always 0 in the statistics (an empty plate slot of a 1-plate stage); then it is 0.5.
  // Floored at std 1 it passes as 0.5, as through identity statistics; unfloored it is 0.5e4 -> +10.
  Mat<float> seen(3, 64);
  Rng rng(3);
  for (Index j = 0; j < seen.cols(); ++j) {
    seen(0, j) = static_cast<float>(rng.uniform());
    seen(1, j) = static_cast<float>(rng.uniform());
    seen(2, j) = 0.0f;
  }
  Mat<float> x(3, 1);
  x << 0.3f, 0.6f, 0.5f;
  const Mat<float> h0(0, 1);
  const Vec<float> start = Vec<float>::Zero(1);
  auto features = [&](double floor, bool identity_for_feature_2) {
    Actor<float> a({small_trunk(floor), 1, 0.0, -5.0, 2.0, false}, 7);
    a.update_input_stats(seen);
    if (identity_for_feature_2) {
      RunningMeanStd s = a.input_stats();
      Eigen::VectorXd var(3);
      var << s.var()(0), s.var()(1), 1.0;
      s.set_state(s.count(), s.mean(), var);
      a.set_input_stats(s);
    }
    return Mat<float>(a.forward(x, h0, start, 1).mean);
  };
  const Mat<float> floored = features(1.0, false);
  const Mat<float> reference = features(1.0, true);
  EXPECT_NEAR(floored(0, 0), reference(0, 0), 1e-6f);
  const Mat<float> old = features(0.0, false);
  const Mat<float> old_reference = features(0.0, true);
  EXPECT_GT(std::abs(old(0, 0) - old_reference(0, 0)), 1e-4f);  // the +10 spike of the old floor
  EXPECT_THROW((void)Trunk<float>(small_trunk(-1.0)), std::invalid_argument);
}

TEST(InputNormaliser, TheFloorIsSavedAndOldFilesKeepTheirs) {
  Model m = test::make_test_model();
  for (auto& a : m.actors) a.config.trunk.input_std_floor = 1.0;
  const Model back = parse_model(serialize_model(m));
  for (const auto& a : back.actors) EXPECT_EQ(a.config.trunk.input_std_floor, 1.0);
  // The shipped models (format 2) read with the normalisation they were trained with, and written
  // again as format 3 they act bit for bit the same.
  const Model shipped = load_model(std::string(HBEAM_MODELS_DIR) + "/rmappo.hbm");
  for (const auto& a : shipped.actors) EXPECT_EQ(a.config.trunk.input_std_floor, 0.0);
  const Model again = parse_model(serialize_model(shipped));
  ActorRuntime before(shipped);
  ActorRuntime after(again);
  const AgentId w0 = before.add_agent(kWelderActor);
  const AgentId w1 = after.add_agent(kWelderActor);
  const Index obs = shipped.actors[1].config.trunk.input_dim;
  Rng rng(9);
  for (int step = 0; step < 20; ++step) {
    std::vector<float> o(static_cast<std::size_t>(obs));
    for (float& v : o) v = static_cast<float>(rng.uniform());
    float a0 = 0, a1 = 0;
    ASSERT_EQ(before.act(w0, o, {&a0, 1}), ActStatus::ok);
    ASSERT_EQ(after.act(w1, o, {&a1, 1}), ActStatus::ok);
    EXPECT_EQ(std::bit_cast<std::uint32_t>(a0), std::bit_cast<std::uint32_t>(a1));
  }
}

// ---------------------------------------------------------------------------- the trainer

TrainerConfig small_run() {
  TrainerConfig c;
  c.recurrent = false;
  c.min_plates = 1;
  c.max_plates = 1;
  c.envs = 4;
  c.rollout_steps = 40;
  c.hidden = 16;
  c.total_steps = 4 * 40 * 4;
  c.threads = 1;
  c.eval_every = 0;
  return c;
}

TEST(TrainerLogStd, StartsAtStdOneAndIsFlooredInTheModel) {
  MappoTrainer trainer(small_run(), sim::CellParams{});
  const Model m = trainer.model();
  for (const auto& a : m.actors) {
    EXPECT_EQ(a.parameters.back(), 0.0f) << a.name;  // the raw log std, last in the flat layout
    EXPECT_NEAR(a.config.log_std_min, std::log(0.1), 0.01) << a.name;
    Actor<float> actor = make_actor<float>(a);
    actor.parameters().back() = -9.0f;  // far below the floor
    EXPECT_NEAR(actor.head().log_std()(0), a.config.log_std_min, 1e-6) << a.name;
  }
}

TEST(TrainerLogStd, TheAnnealCapsTheStdFromItsStartToItsEnd) {
  // From half of the run the log std is capped, the cap falling from where it stood (0) to -3 at the
  // last iteration; before, nothing is capped.
  TrainerConfig c = small_run();
  c.log_std_min = -4.0;
  c.anneal_log_std_to = -3.0;
  c.anneal_from = 0.5;
  MappoTrainer trainer(c, sim::CellParams{});
  double before_anneal = -99.0;
  double last = 0.0;
  int iterations = 0;
  while (!trainer.finished()) {
    const IterationStats s = trainer.iterate();
    ++iterations;
    if (iterations == 1) before_anneal = s.log_std;
    last = s.log_std;
  }
  ASSERT_GE(iterations, 4);
  EXPECT_GT(before_anneal, -0.5) << "no cap in the first half";
  // The last iteration's rollout ran under a cap of -3 * (n - 1 - n/2) / (n/2) or lower.
  const double n = iterations;
  const double cap = -3.0 * ((n - 1.0) / n - 0.5) / 0.5;
  EXPECT_LE(last, cap + 0.2) << "updates move it a little past the cap";
  c.anneal_from = 1.0;
  EXPECT_THROW(c.validate(), std::invalid_argument);
}

TEST(TrainerKlStop, TheEpochsStopOnceApproxKlExceedsTheTarget) {
  // A learning rate far too large moves the policy a long way per mini-batch: with the target the
  // epochs stop after a few updates; without it all 8 x 4 run.
  TrainerConfig c = small_run();
  c.actor_lr = 0.05;
  c.ppo_epochs = 8;
  c.mini_batches = 4;
  c.target_kl = 0.02;
  MappoTrainer stopped(c, sim::CellParams{});
  const IterationStats s = stopped.iterate();
  EXPECT_TRUE(s.kl_stopped);
  EXPECT_LT(s.updates, 32);
  EXPECT_GE(s.updates, 1);
  c.target_kl = 0.0;
  MappoTrainer free_run(c, sim::CellParams{});
  const IterationStats f = free_run.iterate();
  EXPECT_FALSE(f.kl_stopped);
  EXPECT_EQ(f.updates, 32);
}

TEST(TrainerTimeLimit, EpisodesAreCutAtTheLimitAndResetsAreStaggered) {
  // A 1-plate job's LB is dozens of steps; cut at 1 x LB the untrained policy cannot finish, so
  // every counted episode is a truncation. Staggered, env 0's first episode is cut at a quarter of
  // its limit: resets begin in the first iterations, which they do not when the envs start together.
  TrainerConfig c = small_run();
  c.rollout_steps = 10;
  c.total_steps = 4 * 10 * 30;
  c.train_step_limit_factor = 1.0;
  auto run = [&](bool stagger, int iterations) {
    c.stagger_resets = stagger;
    MappoTrainer t(c, sim::CellParams{});
    std::vector<IterationStats> out;
    for (int i = 0; i < iterations; ++i) out.push_back(t.iterate());
    return out;
  };
  const auto staggered = run(true, 30);
  const auto together = run(false, 30);
  auto first_reset = [](const std::vector<IterationStats>& h) {
    for (const auto& s : h) {
      if (s.resets > 0) return s.iteration;
    }
    return 0;
  };
  ASSERT_GT(first_reset(staggered), 0);
  ASSERT_GT(first_reset(together), 0);
  EXPECT_LT(first_reset(staggered), first_reset(together));
  int ended = 0, cut = 0, successes = 0;
  for (const auto& s : together) {
    ended += s.episodes;
    cut += s.truncated;
    successes += static_cast<int>(std::lround(s.success_rate * s.episodes));
  }
  EXPECT_GT(ended, 0);
  EXPECT_EQ(cut + successes, ended);
  EXPECT_GT(cut, 0);
  c.train_step_limit_factor = 0.0;  // only the cell's 2500 steps: nothing cut in 300 steps
  c.stagger_resets = false;
  MappoTrainer uncut(c, sim::CellParams{});
  for (int i = 0; i < 5; ++i) EXPECT_EQ(uncut.iterate().truncated, 0);
}

TEST(TrainerCurriculum, StagesFollowInEqualSharesAndValidateOnTheirPlates) {
  TrainerConfig c = small_run();
  c.curriculum = {{1, 1}, {2, 3}};
  c.eval_jobs = 1;
  MappoTrainer trainer(c, sim::CellParams{});
  ASSERT_EQ(trainer.total_iterations(), 4);
  std::vector<int> stages;
  while (!trainer.finished()) stages.push_back(trainer.iterate().stage);
  EXPECT_EQ(stages, (std::vector<int>{0, 0, 1, 1}));
  std::vector<std::size_t> plates;
  for (const auto& g : trainer.validate(trainer.model())) plates.push_back(g.plates);
  EXPECT_EQ(plates, (std::vector<std::size_t>{2, 3}));
  TrainerConfig bad = small_run();
  bad.curriculum = {{3, 2}};
  EXPECT_THROW(bad.validate(), std::invalid_argument);
}

TEST(TrainerValidation, BothTheMeanAndTheSampledPolicyAreValidated) {
  TrainerConfig c = small_run();
  c.eval_every = 1;
  c.eval_jobs = 2;
  MappoTrainer trainer(c, sim::CellParams{});
  const IterationStats s = trainer.iterate();
  ASSERT_TRUE(s.evaluated);
  EXPECT_GE(s.eval_success_rate, 0.0);
  EXPECT_GE(s.eval_sampled_success_rate, 0.0);
  EXPECT_LE(s.eval_sampled_success_rate, 1.0);
  EXPECT_GT(s.eval_sampled_makespan_over_lb, 0.0);
  // The sampled run is seeded by the job: the same model gives the same numbers.
  const auto a = trainer.validate_sampled(trainer.model());
  const auto b = trainer.validate_sampled(trainer.model());
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) EXPECT_EQ(a[i].mean_makespan_steps, b[i].mean_makespan_steps);
}

}  // namespace
}  // namespace hbeam::policy
