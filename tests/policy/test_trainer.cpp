// The trainer's own pieces: GAE over an agent's decisions on hand-made numbers, configuration
// checks, determinism for a seed with one thread, and the learned controller's model checks.

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <vector>

#include "hbeam/policy/advantage.hpp"
#include "hbeam/policy/learned_controller.hpp"
#include "hbeam/policy/mappo_trainer.hpp"
#include "hbeam/sim/environment.hpp"
#include "hbeam/sim/job_generator.hpp"

namespace hbeam::policy {
namespace {

using ::testing::HasSubstr;

struct Gae {
  std::vector<float> adv, ret;
};

Gae gae(const std::vector<float>& r, const std::vector<float>& v, const std::vector<std::uint8_t>& done,
        const std::vector<float>& active, float bootstrap, float gamma, float lambda) {
  Gae out{std::vector<float>(r.size()), std::vector<float>(r.size())};
  const std::vector<float> no_cut(r.size(), 0.0f);  // done is 0 or 1 (StepEnd::kTerminal) here
  compute_gae(r, v, done, no_cut, active, bootstrap, gamma, lambda, out.adv, out.ret);
  return out;
}

TEST(Gae, AllActiveIsTheClassicRecursion) {
  // gamma 0.5, lambda 0.5; rewards 1, 2; values 1, 1; bootstrap 4.
  // delta1 = 2 + 0.5 * 4 - 1 = 3;  A1 = 3.
  // delta0 = 1 + 0.5 * 1 - 1 = 0.5; A0 = 0.5 + 0.25 * 3 = 1.25.
  const auto g = gae({1, 2}, {1, 1}, {0, 0}, {1, 1}, 4.0f, 0.5f, 0.5f);
  EXPECT_FLOAT_EQ(g.adv[1], 3.0f);
  EXPECT_FLOAT_EQ(g.adv[0], 1.25f);
  EXPECT_FLOAT_EQ(g.ret[0], 2.25f);
  EXPECT_FLOAT_EQ(g.ret[1], 4.0f);
}

TEST(Gae, AnEpisodeEndStopsTheBootstrap) {
  // done after step 0: A0 = 1 - 1 = 0 (neither step 1 nor the bootstrap leak back).
  const auto g = gae({1, 2}, {1, 1}, {1, 0}, {1, 1}, 4.0f, 0.5f, 0.5f);
  EXPECT_FLOAT_EQ(g.adv[0], 0.0f);
  EXPECT_FLOAT_EQ(g.adv[1], 3.0f);
}

TEST(Gae, MaskedStepsFoldIntoTheTransitionBetweenDecisions) {
  // Decisions at steps 0 and 3; steps 1 and 2 are masked and their values (99, garbage) unread.
  // gamma 0.5: from step 0 the rewards 1, 2, 4 sum to 1 + 0.5*2 + 0.25*4 = 3, then 0.125 * V3 (= 8).
  // Step 3: delta3 = 8 + 0.5 * bootstrap(2) - 8 = 1, A3 = 1.
  // Step 0: delta0 = 3 + 0.125 * 8 - 2 = 2; A0 = 2 + lambda(1) * 0.125 * 1 = 2.125.
  const auto g = gae({1, 2, 4, 8}, {2, 99, 99, 8}, {0, 0, 0, 0}, {1, 0, 0, 1}, 2.0f, 0.5f, 1.0f);
  EXPECT_FLOAT_EQ(g.adv[3], 1.0f);
  EXPECT_FLOAT_EQ(g.adv[0], 2.125f);
  EXPECT_FLOAT_EQ(g.adv[1], 0.0f);
  EXPECT_FLOAT_EQ(g.ret[1], 99.0f);  // Masked: the return is the value, so it trains nothing.
}

TEST(Gae, AnEpisodeEndingDuringMaskedStepsIsTerminal) {
  // Decision at step 0, then two masked steps, the episode ending after step 2 (the final return).
  // A0 = 1 + 0.5 * 2 + 0.25 * 4 - 3 = 0: no bootstrap from the next episode's step 3.
  const auto g = gae({1, 2, 4, 100}, {3, 0, 0, 50}, {0, 0, 1, 0}, {1, 0, 0, 1}, 0.0f, 0.5f, 1.0f);
  EXPECT_FLOAT_EQ(g.adv[0], 0.0f);
}

TEST(TrainerConfig, BadValuesAreRefusedByName) {
  auto error = [](auto mutate) {
    TrainerConfig c;
    mutate(c);
    try {
      c.validate();
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_THAT(error([](TrainerConfig& c) { c.rollout_steps = 15; }), HasSubstr("rollout_steps"));
  EXPECT_THAT(error([](TrainerConfig& c) { c.clip_eps = 0; }), HasSubstr("clip_eps"));
  EXPECT_THAT(error([](TrainerConfig& c) { c.max_plates = 40; }), HasSubstr("plates"));
  EXPECT_THAT(error([](TrainerConfig& c) { c.actor_lr = -1; }), HasSubstr("learning rates"));
  EXPECT_EQ(error([](TrainerConfig&) {}), "");
}

TrainerConfig tiny(bool recurrent) {
  TrainerConfig c;
  c.recurrent = recurrent;
  c.min_plates = 1;
  c.max_plates = 2;
  c.envs = 4;
  c.rollout_steps = 40;
  c.hidden = 16;
  c.total_steps = 4 * 40 * 2;
  c.threads = 1;
  c.eval_every = 0;
  return c;
}

TEST(Trainer, IsDeterministicForASeedWithOneThread) {
  for (bool recurrent : {true, false}) {
    MappoTrainer a(tiny(recurrent), sim::CellParams{});
    MappoTrainer b(tiny(recurrent), sim::CellParams{});
    while (!a.finished()) {
      const IterationStats sa = a.iterate();
      const IterationStats sb = b.iterate();
      EXPECT_EQ(sa.policy_loss, sb.policy_loss);
      EXPECT_EQ(sa.value_loss, sb.value_loss);
    }
    EXPECT_TRUE(b.finished());
    EXPECT_EQ(a.model().actors[1].parameters, b.model().actors[1].parameters);
    EXPECT_EQ(a.model().critic->parameters, b.model().critic->parameters);
    EXPECT_EQ(algorithm_name(a.model()), recurrent ? "rmappo" : "mappo");
  }
}

TEST(Trainer, DifferentSeedsTrainDifferentNetworks) {
  TrainerConfig c = tiny(true);
  MappoTrainer a(c, sim::CellParams{});
  c.seed = 2;
  MappoTrainer b(c, sim::CellParams{});
  (void)a.iterate();
  (void)b.iterate();
  EXPECT_NE(a.model().actors[0].parameters, b.model().actors[0].parameters);
}

TEST(MappoTrainer, ContinuesOnlyFromAModelOfTheCurrentObservationLayout) {
  MappoTrainer trainer(tiny(true), sim::CellParams{});
  Model old = trainer.model();
  old.obs_layout_version = 1;
  try {
    trainer.load(old);
    FAIL() << "continued training on another layout's statistics";
  } catch (const ModelError& e) {
    EXPECT_THAT(e.what(), HasSubstr("layout 1"));
  }
  EXPECT_NO_THROW(trainer.load(trainer.model()));
}

TEST(LearnedController, RefusesAModelThatDoesNotFitTheCell) {
  MappoTrainer trainer(tiny(true), sim::CellParams{});
  Model m = trainer.model();
  Model wrong_layout = m;
  wrong_layout.obs_layout_version = 99;
  EXPECT_THROW(LearnedController{wrong_layout}, ModelError);
  Model renamed = m;
  renamed.actors[0].name = "grabber";
  try {
    LearnedController c(renamed);
    FAIL() << "accepted a model without a gripper actor";
  } catch (const ModelError& e) {
    EXPECT_THAT(e.what(), HasSubstr("no actor named 'gripper'"));
  }
}

TEST(LearnedController, DecidesAllFiveAgentsAndKeepsMatesApart) {
  MappoTrainer trainer(tiny(true), sim::CellParams{});
  LearnedController c(trainer.model(), "rmappo");
  const sim::CellParams params;
  sim::Environment env(params);
  const sim::Job job = sim::generate_job(4, 9, params);
  const sim::EpisodeResult r = sim::run_episode(env, c, job);
  for (auto s : c.last_status()) EXPECT_EQ(s, ActStatus::ok);
  EXPECT_FALSE(r.collision);  // The separation shield holds whatever the network does.
}

}  // namespace
}  // namespace hbeam::policy

namespace hbeam::policy {
namespace {

double success_rate(const std::vector<sim::GroupStats>& groups) {
  double ok = 0.0, jobs = 0.0;
  for (const auto& g : groups) {
    ok += static_cast<double>(g.successes);
    jobs += static_cast<double>(g.jobs);
  }
  return ok / jobs;
}

TEST(Trainer, ShortTrainingOnOnePlateJobsRaisesTheSuccessRate) {
  // Deterministic with one thread: the same numbers on every run. The untrained mean policy does
  // not finish a single one-plate job of the 20; 200k steps (seconds) teach it to finish many.
  TrainerConfig c;
  c.recurrent = false;
  c.min_plates = 1;
  c.max_plates = 1;
  c.envs = 32;
  c.hidden = 16;
  c.actor_lr = 2e-3;
  c.critic_lr = 2e-3;
  c.entropy_coef = 0.001;
  c.total_steps = 200'000;
  c.threads = 1;
  c.eval_every = 5;
  c.eval_jobs = 20;
  MappoTrainer trainer(c, sim::CellParams{});
  const double before = success_rate(trainer.validate(trainer.model()));
  double best = 0.0;
  while (!trainer.finished()) {
    const IterationStats s = trainer.iterate();
    if (s.evaluated) best = std::max(best, s.eval_success_rate);
  }
  EXPECT_LE(before, 0.05);
  EXPECT_GE(best, before + 0.25);
  EXPECT_GE(success_rate(trainer.validate(trainer.best_model())), best - 1e-12);
}

}  // namespace
}  // namespace hbeam::policy

namespace hbeam::policy {
namespace {

TEST(Trainer, ImitationClonesTheLowestFirstRuleQuickly) {
  // A few DAgger iterations on 6-10 plate jobs: the untrained mean policy finishes none of the
  // validation jobs; cloned, it finishes most. The log std is left alone, and the iterations say
  // that they imitated.
  TrainerConfig c;
  c.recurrent = false;
  c.envs = 16;
  c.hidden = 32;
  c.actor_lr = 1e-3;
  c.ppo_epochs = 10;
  c.mini_batches = 4;
  c.total_steps = 30 * 16 * 200;
  c.imitation_iterations = 30;
  c.threads = 1;
  c.eval_every = 0;
  c.eval_jobs = 4;
  MappoTrainer trainer(c, sim::CellParams{});
  const Model untrained = trainer.model();
  const double before = success_rate(trainer.validate(untrained));
  while (!trainer.finished()) EXPECT_TRUE(trainer.iterate().imitation);
  const Model cloned = trainer.model();
  EXPECT_LE(before, 0.05);
  EXPECT_GE(success_rate(trainer.validate(cloned)), 0.6);
  for (std::size_t a = 0; a < 2; ++a)
    EXPECT_EQ(cloned.actors[a].parameters.back(), untrained.actors[a].parameters.back());
}

TEST(Trainer, LoadContinuesFromAModelOfTheSameShape) {
  MappoTrainer first(tiny(true), sim::CellParams{});
  (void)first.iterate();
  const Model saved = first.model();
  MappoTrainer second(tiny(true), sim::CellParams{});
  second.load(saved);
  EXPECT_EQ(second.model().actors[0].parameters, saved.actors[0].parameters);
  EXPECT_EQ(second.model().actors[1].parameters, saved.actors[1].parameters);
  EXPECT_EQ(second.model().critic->parameters, saved.critic->parameters);
  TrainerConfig wider = tiny(true);
  wider.hidden = 24;
  MappoTrainer third(wider, sim::CellParams{});
  EXPECT_THROW(third.load(saved), ModelError);
  MappoTrainer mlp(tiny(false), sim::CellParams{});
  EXPECT_THROW(mlp.load(saved), ModelError);
}

}  // namespace
}  // namespace hbeam::policy
