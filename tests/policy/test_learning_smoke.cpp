// The learner learns: PPO from the reward alone (no imitation) on 1-plate jobs, one thread, a fixed
// seed, must finish more than 80% of 100 held-out 1-plate jobs with its mean policy, in well under
// 90 s of an optimised build (about 25 s on the 2-core machine of issue #15). Its own binary, so that
// the quick policy tests stay quick; skipped in debug and sanitizer builds, which are many times slower.

#include <gtest/gtest.h>

#include <chrono>
#include <cstdlib>
#include <memory>

#include "hbeam/policy/learned_controller.hpp"
#include "hbeam/policy/mappo_trainer.hpp"
#include "hbeam/sim/evaluation.hpp"

namespace hbeam::policy {
namespace {

TEST(LearningSmoke, PpoFromTheRewardFinishesMostHeldOutOnePlateJobs) {
#if !defined(NDEBUG) || defined(HBEAM_SANITIZED)
  GTEST_SKIP() << "the 90 s budget is an optimised build's";
#endif
  TrainerConfig c;  // the defaults of a new run: Adam, std 1, entropy 0.01, KL stop, 3 x LB cut
  c.recurrent = false;
  c.min_plates = 1;
  c.max_plates = 1;
  c.total_steps = 150'000;
  c.threads = 1;
  c.eval_every = 5;
  c.eval_jobs = 50;
  c.eval_sampled = false;
  // HBEAM_SMOKE_SEED picks another seed, to see the margin (1: the test's).
  if (const char* s = std::getenv("HBEAM_SMOKE_SEED")) c.seed = std::strtoull(s, nullptr, 10);
  const sim::CellParams params;
  const auto start = std::chrono::steady_clock::now();
  MappoTrainer trainer(c, params);
  while (!trainer.finished()) (void)trainer.iterate();
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  // Held out: neither the training stream's jobs nor the validation jobs that chose the best model.
  const auto jobs = sim::standard_jobs(params, 1, 1, 100, 0x5e1d0ff);
  const Model best = trainer.best_model();
  const auto groups = sim::evaluate_jobs(
      params, jobs, [&best] { return std::make_unique<LearnedController>(best); }, 1);
  ASSERT_EQ(groups.size(), 1U);
  const double success = static_cast<double>(groups[0].successes) / static_cast<double>(groups[0].jobs);
  RecordProperty("held_out_success", std::to_string(success));
  RecordProperty("train_seconds", std::to_string(seconds));
  std::printf("seed %llu: held-out success %.2f after %.1f s of training\n",
              static_cast<unsigned long long>(c.seed), success, seconds);
  EXPECT_GT(success, 0.8);  // the time is reported, not tested: the step budget bounds the work
}

}  // namespace
}  // namespace hbeam::policy
