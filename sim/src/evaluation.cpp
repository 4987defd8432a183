#include "hbeam/sim/evaluation.hpp"

#include <algorithm>
#include <atomic>
#include <exception>
#include <map>
#include <thread>

#include "hbeam/sim/job_generator.hpp"

namespace hbeam::sim {

namespace {

/// An episode's outcome with its team return beside it.
struct ScoredEpisode {
  EpisodeResult result;
  double team_reward = 0.0;
};

}  // namespace

std::vector<Job> standard_jobs(const CellParams& params, std::size_t min_plates, std::size_t max_plates,
                               std::size_t jobs_per_group, std::uint64_t seed) {
  std::vector<Job> jobs;
  jobs.reserve((max_plates - min_plates + 1) * jobs_per_group);
  for (std::size_t n = min_plates; n <= max_plates; ++n) {
    for (std::size_t j = 0; j < jobs_per_group; ++j) jobs.push_back(generate_group_job(n, j, seed, params));
  }
  return jobs;
}

std::vector<GroupStats> evaluate_jobs(const CellParams& params, const std::vector<Job>& jobs,
                                      const ControllerFactory& factory, unsigned threads) {
  std::vector<ScoredEpisode> results(jobs.size());
  threads = std::max(1u, std::min<unsigned>(threads, static_cast<unsigned>(jobs.size())));
  // Environments and controllers are made here, so that bad parameters throw before any thread starts.
  std::vector<Environment> envs(threads, Environment(params));
  std::vector<std::unique_ptr<Controller>> controllers;
  for (unsigned t = 0; t < threads; ++t) controllers.push_back(factory());
  std::atomic<std::size_t> next{0};
  std::vector<std::exception_ptr> errors(threads);
  auto worker = [&](unsigned t) {
    try {
      for (std::size_t i = next++; i < jobs.size(); i = next++)
        results[i].result = run_episode(envs[t], *controllers[t], jobs[i], &results[i].team_reward);
    } catch (...) {
      errors[t] = std::current_exception();
      next = jobs.size();
    }
  };
  std::vector<std::thread> pool;
  for (unsigned t = 1; t < threads; ++t) pool.emplace_back(worker, t);
  worker(0);
  for (auto& thread : pool) thread.join();
  for (const auto& error : errors) {
    if (error) std::rethrow_exception(error);
  }

  std::map<std::size_t, GroupStats> groups;
  for (std::size_t i = 0; i < jobs.size(); ++i) {
    const EpisodeResult& r = results[i].result;
    GroupStats& g = groups[jobs[i].size()];
    g.plates = jobs[i].size();
    ++g.jobs;
    g.successes += r.success ? 1u : 0u;
    g.collisions += r.collision ? 1u : 0u;
    const int makespan = r.success ? r.makespan_steps : params.max_steps;
    g.makespans.push_back(makespan);
    g.mean_makespan_steps += makespan;
    g.mean_lb_steps += r.lb_steps;
    g.mean_wait_steps += r.wait_steps;
    g.mean_team_reward += results[i].team_reward;
  }
  std::vector<GroupStats> out;
  for (auto& [plates, g] : groups) {
    const auto n = static_cast<double>(g.jobs);
    g.mean_makespan_steps /= n;
    g.mean_makespan_seconds = g.mean_makespan_steps * params.dt;
    g.mean_lb_steps /= n;
    g.mean_wait_steps /= n;
    g.mean_team_reward /= n;
    g.makespan_over_lb = g.mean_makespan_steps / g.mean_lb_steps;
    out.push_back(std::move(g));
  }
  return out;
}

}  // namespace hbeam::sim
