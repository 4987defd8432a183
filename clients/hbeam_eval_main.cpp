// hbeam-eval: runs a scheduler over seeded random jobs (or a job file) and prints per plate count the
// success rate, makespan, lower bound, makespan over LB, waiting time and collisions.

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "hbeam/policy/learned_controller.hpp"
#include "hbeam/sim/evaluation.hpp"
#include "hbeam/sim/fixed_policy.hpp"
#include "hbeam/sim/planner.hpp"

namespace {

using hbeam::sim::CellParams;
using hbeam::sim::GroupStats;

constexpr const char* kUsage =
    "usage: hbeam-eval --policy fixed|planner|MODEL_FILE [--plates A-B] [--jobs N] [--seed S]\n"
    "                  [--job FILE] [--cell FILE] [--threads T] [--json]\n"
    "  --plates A-B  plate counts of the random jobs (default 6-10)\n"
    "  --jobs N      random jobs per plate count (default 200)\n"
    "  --seed S      base seed of the random jobs (default 1)\n"
    "  --job FILE    run the job(s) of a job file instead of random jobs\n"
    "  --cell FILE   cell parameters (JSON; defaults are workcell.md's)\n"
    "  --threads T   worker threads (default: all cores); results do not depend on it\n"
    "  --json        print one JSON object {\"groups\": [...]} and nothing else\n";

struct Options {
  std::string policy;
  std::size_t min_plates = 6;
  std::size_t max_plates = 10;
  std::size_t jobs = 200;
  std::uint64_t seed = 1;
  std::optional<std::string> job_file;
  std::optional<std::string> cell_file;
  unsigned threads = std::max(1u, std::thread::hardware_concurrency());
  bool json = false;
};

[[noreturn]] void fail(const std::string& message) {
  std::cerr << "hbeam-eval: " << message << "\n";
  std::exit(2);
}

unsigned long long parse_count(const std::string& text, const std::string& flag, unsigned long long max) {
  std::size_t used = 0;
  unsigned long long value = 0;
  try {
    value = std::stoull(text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used != text.size() || text.empty() || text[0] == '-' || value > max) {
    fail(flag + " takes a whole number up to " + std::to_string(max) + " (got '" + text + "')");
  }
  return value;
}

Options parse(int argc, char** argv) {
  Options o;
  std::vector<std::string> args(argv + 1, argv + argc);
  for (std::size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    auto value = [&]() -> const std::string& {
      if (i + 1 >= args.size()) fail(a + " needs a value");
      return args[++i];
    };
    if (a == "--policy") {
      o.policy = value();
    } else if (a == "--plates") {
      const std::string v = value();
      const auto dash = v.find('-');
      const std::string lo = dash == std::string::npos ? v : v.substr(0, dash);
      const std::string hi = dash == std::string::npos ? v : v.substr(dash + 1);
      o.min_plates = parse_count(lo, "--plates", hbeam::sim::kMaxPlates);
      o.max_plates = parse_count(hi, "--plates", hbeam::sim::kMaxPlates);
      if (o.min_plates == 0 || o.min_plates > o.max_plates)
        fail("--plates takes A-B with 1 <= A <= B (got '" + v + "')");
    } else if (a == "--jobs") {
      o.jobs = parse_count(value(), "--jobs", 1'000'000);
      if (o.jobs == 0) fail("--jobs must be at least 1");
    } else if (a == "--seed") {
      o.seed = parse_count(value(), "--seed", ~0ULL);
    } else if (a == "--job") {
      o.job_file = value();
    } else if (a == "--cell") {
      o.cell_file = value();
    } else if (a == "--threads") {
      o.threads = static_cast<unsigned>(parse_count(value(), "--threads", 256));
      if (o.threads == 0) fail("--threads must be at least 1");
    } else if (a == "--json") {
      o.json = true;
    } else if (a == "--help" || a == "-h") {
      std::cout << kUsage;
      std::exit(0);
    } else {
      fail("unknown argument '" + a + "'\n" + kUsage);
    }
  }
  if (o.policy.empty()) fail(std::string("--policy is required\n") + kUsage);
  return o;
}

hbeam::sim::ControllerFactory make_factory(const std::string& policy) {
  if (policy == "fixed") return [] { return std::make_unique<hbeam::sim::FixedPolicy>(); };
  if (policy == "planner") return [] { return std::make_unique<hbeam::sim::Planner>(); };
  if (!std::filesystem::exists(policy))
    fail("--policy '" + policy + "' is neither fixed, planner nor a model file");
  // Load (and fully check) once here, so that a bad file is one clear error; each thread then gets
  // its own controller built from the checked model.
  const auto model = std::make_shared<hbeam::policy::Model>(hbeam::policy::load_model(policy));
  const std::string name = hbeam::policy::algorithm_name(*model);
  (void)hbeam::policy::LearnedController(*model, name);
  return [model, name] { return std::make_unique<hbeam::policy::LearnedController>(*model, name); };
}

void print_table(const std::string& policy, const std::vector<GroupStats>& groups) {
  std::printf("policy: %s\n", policy.c_str());
  std::printf("%6s %6s %8s %10s %9s %9s %8s %9s %10s\n", "plates", "jobs", "success", "makespan", "seconds",
              "LB", "over LB", "wait", "collisions");
  for (const auto& g : groups) {
    std::printf("%6zu %6zu %7.1f%% %10.1f %9.2f %9.1f %8.4f %9.1f %10zu\n", g.plates, g.jobs,
                100.0 * g.success_rate(), g.mean_makespan_steps, g.mean_makespan_seconds, g.mean_lb_steps,
                g.makespan_over_lb, g.mean_wait_steps, g.collisions);
  }
}

void print_json(const std::string& policy, const std::vector<GroupStats>& groups) {
  nlohmann::json out = {{"policy", policy}, {"groups", nlohmann::json::array()}};
  for (const auto& g : groups) {
    out["groups"].push_back({{"plates", g.plates},
                             {"jobs", g.jobs},
                             {"success_rate", g.success_rate()},
                             {"collisions", g.collisions},
                             {"mean_makespan_steps", g.mean_makespan_steps},
                             {"mean_makespan_seconds", g.mean_makespan_seconds},
                             {"mean_lb_steps", g.mean_lb_steps},
                             {"makespan_over_lb", g.makespan_over_lb},
                             {"mean_wait_steps", g.mean_wait_steps}});
  }
  std::cout << out.dump() << "\n";
}

}  // namespace

int main(int argc, char** argv) {
  const Options o = parse(argc, argv);
  try {
    const CellParams params = o.cell_file ? CellParams::from_file(*o.cell_file) : CellParams{};
    std::vector<hbeam::sim::Job> jobs;
    if (o.job_file) {
      auto parsed = hbeam::sim::load_job_file(*o.job_file, params);
      if (!parsed.ok()) fail(parsed.error);
      jobs = std::move(parsed.jobs);
    } else {
      if (o.max_plates > static_cast<std::size_t>(params.max_plates)) {
        fail("--plates goes beyond max_plates = " + std::to_string(params.max_plates));
      }
      jobs = hbeam::sim::standard_jobs(params, o.min_plates, o.max_plates, o.jobs, o.seed);
    }
    const auto factory = make_factory(o.policy);
    const auto groups = hbeam::sim::evaluate_jobs(params, jobs, factory, o.threads);
    if (o.json) {
      print_json(o.policy, groups);
    } else {
      print_table(o.policy, groups);
    }
  } catch (const std::exception& e) {
    fail(e.what());
  }
  return 0;
}
