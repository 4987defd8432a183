#include "training_common.hpp"

#include <array>
#include <limits>
#include <map>
#include <memory>
#include <stdexcept>
#include <string>

#include "hbeam/policy/learned_controller.hpp"
#include "hbeam/sim/job_generator.hpp"

namespace hbeam::policy::detail {

void validate_run_settings(const char* who, const RunSettings& s) {
  auto fail = [who](const std::string& what) { throw std::invalid_argument(std::string(who) + ": " + what); };
  if (s.min_plates < 1 || s.max_plates < s.min_plates || s.max_plates > sim::kMaxPlates)
    fail("plates must be A-B, 1 <= A <= B <= 32");
  if (s.envs < 1 || s.envs > 1024) fail("envs must be 1..1024");
  if (s.total_steps < 1) fail("total_steps must be positive");
  if (s.threads < 1) fail("threads must be at least 1");
  if (s.eval_every < 0 || s.eval_jobs < 1) fail("eval_every must be >= 0 and eval_jobs >= 1");
}

sim::Job random_training_job(const sim::CellParams& params, std::size_t min_plates, std::size_t max_plates,
                             Rng& rng) {
  const std::uint64_t span = max_plates - min_plates + 1;
  const std::size_t n = min_plates + static_cast<std::size_t>(rng.next_u64() % span);
  return sim::generate_job(n, rng.next_u64(), params);
}

void summarize_episodes(const std::vector<std::vector<EpisodeRecord>>& finished, IterationStats& stats) {
  double reward_sum = 0.0, makespan = 0.0, lb = 0.0;
  int successes = 0;
  std::map<std::size_t, std::array<double, 5>> per_group;  // episodes, reward, makespan, lb, successes
  for (const auto& list : finished) {
    for (const auto& ep : list) {
      ++stats.episodes;
      reward_sum += ep.reward;
      makespan += ep.makespan;
      lb += ep.lb;
      successes += ep.success ? 1 : 0;
      stats.truncated += ep.truncated ? 1 : 0;
      auto& g = per_group[ep.plates];
      g[0] += 1.0;
      g[1] += ep.reward;
      g[2] += ep.makespan;
      g[3] += ep.lb;
      g[4] += ep.success ? 1.0 : 0.0;
    }
  }
  for (const auto& [plates, g] : per_group) {
    stats.groups.push_back({plates, static_cast<int>(g[0]), g[1] / g[0], g[2] / g[3], g[4] / g[0]});
  }
  stats.mean_episode_reward =
      stats.episodes > 0 ? reward_sum / stats.episodes : std::numeric_limits<double>::quiet_NaN();
  stats.success_rate = stats.episodes > 0 ? static_cast<double>(successes) / stats.episodes : 0.0;
  stats.makespan_over_lb = lb > 0 ? makespan / lb : std::numeric_limits<double>::quiet_NaN();
}

std::vector<sim::GroupStats> validate_model(const sim::CellParams& params, const std::vector<sim::Job>& jobs,
                                            const Model& model, unsigned threads) {
  return sim::evaluate_jobs(
      params, jobs, [&model] { return std::make_unique<LearnedController>(model); }, threads);
}

ValidationScore score(const std::vector<sim::GroupStats>& groups) noexcept {
  double ms = 0.0, l = 0.0, ok = 0.0, jobs = 0.0;
  for (const auto& g : groups) {
    ms += g.mean_makespan_steps * static_cast<double>(g.jobs);
    l += g.mean_lb_steps * static_cast<double>(g.jobs);
    ok += static_cast<double>(g.successes);
    jobs += static_cast<double>(g.jobs);
  }
  ValidationScore s;
  s.makespan_over_lb = l > 0 ? ms / l : std::numeric_limits<double>::quiet_NaN();
  s.success_rate = jobs > 0 ? ok / jobs : 0.0;
  return s;
}

}  // namespace hbeam::policy::detail
