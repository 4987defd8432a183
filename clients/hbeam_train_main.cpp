// hbeam-train: trains rMAPPO or MAPPO on the work cell environment and writes a model file, a CSV log
// of every iteration and periodic checkpoints; --sweep runs the paper's figure 10 grid.

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "cli_args.hpp"
#include "hbeam/policy/mappo_trainer.hpp"
#include "hbeam/policy/model_file.hpp"

namespace {

using hbeam::policy::IterationStats;
using hbeam::policy::MappoTrainer;
using hbeam::policy::TrainerConfig;

constexpr const char* kUsage =
    "usage: hbeam-train --algo rmappo|mappo [--plates A-B] [--seed S] [--out FILE] [--steps N]\n"
    "                   [--log FILE] [--envs N] [--threads T] [--lr X] [--critic-lr X] [--clip E]\n"
    "                   [--entropy X] [--epochs K] [--mini-batches M] [--hidden H] [--adam]\n"
    "                   [--eval-every K] [--eval-jobs N] [--checkpoint-every K] [--cell FILE]\n"
    "                   [--init MODEL] [--imitate K]\n"
    "                   [--quiet]\n"
    "       hbeam-train --sweep [--algo ...] [--plates A-B] [--steps N] [--seeds K] [--log FILE]\n"
    "  --steps N       environment steps to train for (default 2000000)\n"
    "  --out FILE      model file (default models/<algo>.hbm); the best validated model is kept\n"
    "  --log FILE      CSV log of every iteration (default <out>.csv)\n"
    "  --threads T     worker threads; 1 makes a run deterministic for its seed (default 2)\n"
    "  --init MODEL    continue from a model file (a curriculum stage); optimiser state restarts\n"
    "  --eval-jobs N   validation jobs per plate count; the best validated model is the one written\n"
    "  --imitate K     the first K iterations clone the lowest-first rule (DAgger: the rule drives a\n"
    "                  share of the steps falling from all to none) instead of PPO; PPO follows\n"
    "  --sweep         initial learning rate x clip epsilon grid, several seeds, reporting the mean\n"
    "                  reward of the last 10 iterations (the paper's figure 10)\n";

[[noreturn]] void fail(const std::string& message) {
  std::cerr << "hbeam-train: " << message << "\n";
  std::exit(2);
}

struct Options {
  TrainerConfig config;
  std::string algo = "rmappo";
  std::optional<std::string> out;
  std::optional<std::string> log;
  std::optional<std::string> cell;
  std::optional<std::string> init;
  int checkpoint_every = 25;
  bool sweep = false;
  int seeds = 3;
  bool quiet = false;
};

Options parse(int argc, char** argv) {
  Options o;
  std::vector<std::string> args(argv + 1, argv + argc);
  for (std::size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    auto value = [&]() -> const std::string& {
      if (i + 1 >= args.size()) fail(a + " needs a value");
      return args[++i];
    };
    if (a == "--algo") {
      o.algo = value();
      if (o.algo != "rmappo" && o.algo != "mappo")
        fail("--algo takes rmappo or mappo (got '" + o.algo + "')");
    } else if (a == "--plates") {
      const auto range = hbeam::cli::parse_plates(value(), "--plates", hbeam::sim::kMaxPlates);
      o.config.min_plates = range.min;
      o.config.max_plates = range.max;
    } else if (a == "--seed") {
      o.config.seed = static_cast<std::uint64_t>(hbeam::cli::parse_whole(value(), "--seed", 0, 1ULL << 62));
    } else if (a == "--out") {
      o.out = value();
    } else if (a == "--log") {
      o.log = value();
    } else if (a == "--init") {
      o.init = value();
    } else if (a == "--cell") {
      o.cell = value();
    } else if (a == "--steps") {
      o.config.total_steps =
          static_cast<std::int64_t>(hbeam::cli::parse_whole(value(), "--steps", 1, 1ULL << 40));
    } else if (a == "--envs") {
      o.config.envs = static_cast<int>(hbeam::cli::parse_whole(value(), "--envs", 1, 1024));
    } else if (a == "--threads") {
      o.config.threads = static_cast<unsigned>(hbeam::cli::parse_whole(value(), "--threads", 1, 64));
    } else if (a == "--lr") {
      o.config.actor_lr = hbeam::cli::parse_number(value(), "--lr");
      o.config.critic_lr = o.config.actor_lr;
    } else if (a == "--critic-lr") {
      o.config.critic_lr = hbeam::cli::parse_number(value(), "--critic-lr");
    } else if (a == "--clip") {
      o.config.clip_eps = hbeam::cli::parse_number(value(), "--clip");
    } else if (a == "--entropy") {
      o.config.entropy_coef = hbeam::cli::parse_number(value(), "--entropy");
    } else if (a == "--epochs") {
      o.config.ppo_epochs = static_cast<int>(hbeam::cli::parse_whole(value(), "--epochs", 1, 100));
    } else if (a == "--mini-batches") {
      o.config.mini_batches = static_cast<int>(hbeam::cli::parse_whole(value(), "--mini-batches", 1, 1000));
    } else if (a == "--hidden") {
      o.config.hidden = static_cast<int>(hbeam::cli::parse_whole(value(), "--hidden", 1, 1024));
    } else if (a == "--adam") {
      o.config.adam = true;
    } else if (a == "--eval-every") {
      o.config.eval_every = static_cast<int>(hbeam::cli::parse_whole(value(), "--eval-every", 0, 1'000'000));
    } else if (a == "--eval-jobs") {
      o.config.eval_jobs = static_cast<std::size_t>(hbeam::cli::parse_whole(value(), "--eval-jobs", 1, 10'000));
    } else if (a == "--imitate") {
      o.config.imitation_iterations =
          static_cast<int>(hbeam::cli::parse_whole(value(), "--imitate", 0, 1'000'000));
    } else if (a == "--checkpoint-every") {
      o.checkpoint_every =
          static_cast<int>(hbeam::cli::parse_whole(value(), "--checkpoint-every", 0, 1'000'000));
    } else if (a == "--sweep") {
      o.sweep = true;
    } else if (a == "--seeds") {
      o.seeds = static_cast<int>(hbeam::cli::parse_whole(value(), "--seeds", 1, 100));
    } else if (a == "--quiet") {
      o.quiet = true;
    } else if (a == "--help" || a == "-h") {
      std::cout << kUsage;
      std::exit(0);
    } else {
      fail("unknown argument '" + a + "'\n" + kUsage);
    }
  }
  o.config.recurrent = o.algo == "rmappo";
  return o;
}

std::string duration(double seconds) {
  const auto s = static_cast<long long>(seconds);
  char buf[32];
  std::snprintf(buf, sizeof buf, "%lldh%02lldm%02llds", s / 3600, (s / 60) % 60, s % 60);
  return buf;
}

void csv_header(std::ostream& out) {
  out << "iteration,env_steps,episodes,mean_episode_reward,success_rate,makespan_over_lb,policy_loss,value_"
         "loss,"
         "entropy,approx_kl,clip_fraction,grad_norm,actor_lr,steps_per_second,eval_makespan_over_lb,"
         "eval_success_rate,imitation\n";
}

void csv_row(std::ostream& out, const IterationStats& s) {
  out << s.iteration << ',' << s.env_steps << ',' << s.episodes << ',' << s.mean_episode_reward << ','
      << s.success_rate << ',' << s.makespan_over_lb << ',' << s.policy_loss << ',' << s.value_loss << ','
      << s.entropy << ',' << s.approx_kl << ',' << s.clip_fraction << ',' << s.grad_norm << ',' << s.actor_lr
      << ',' << s.steps_per_second << ',';
  if (s.evaluated) {
    out << s.eval_makespan_over_lb << ',' << s.eval_success_rate;
  } else {
    out << ',';
  }
  out << ',' << (s.imitation ? 1 : 0) << '\n';
  out.flush();
}

// Trains one configuration; returns the per-iteration stats.
std::vector<IterationStats> train(const Options& o, const hbeam::sim::CellParams& params,
                                  const std::string& out_path, std::ostream* csv,
                                  std::ostream* groups_csv = nullptr) {
  MappoTrainer trainer(o.config, params);
  if (o.init) trainer.load(hbeam::policy::load_model(*o.init));
  std::vector<IterationStats> history;
  const auto start = std::chrono::steady_clock::now();
  const int total = trainer.total_iterations();
  while (!trainer.finished()) {
    const IterationStats s = trainer.iterate();
    history.push_back(s);
    if (csv != nullptr) csv_row(*csv, s);
    if (groups_csv != nullptr) {
      for (const auto& g : s.groups) {
        *groups_csv << s.iteration << ',' << s.env_steps << ',' << g.plates << ',' << g.episodes << ','
                    << g.mean_reward << ',' << g.makespan_over_lb << ',' << g.success_rate << '\n';
      }
      groups_csv->flush();
    }
    const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    const double left = elapsed / s.iteration * (total - s.iteration);
    if (!o.quiet) {
      std::fprintf(stderr,
                   "%s %4d/%d  steps %9lld  reward %8.2f  makespan/LB %6.3f  success %5.1f%%  %6.0f "
                   "steps/s  left %s",
                   s.imitation ? "imitate" : "iter   ", s.iteration, total, static_cast<long long>(s.env_steps), s.mean_episode_reward,
                   s.makespan_over_lb, 100.0 * s.success_rate, s.steps_per_second, duration(left).c_str());
      if (s.evaluated)
        std::fprintf(stderr, "  [validation %6.4f, %5.1f%% done]", s.eval_makespan_over_lb,
                     100.0 * s.eval_success_rate);
      std::fprintf(stderr, "\n");
    }
    if (!out_path.empty() && o.checkpoint_every > 0 && s.iteration % o.checkpoint_every == 0) {
      hbeam::policy::save_model(trainer.model(), out_path + ".ckpt");
      hbeam::policy::save_model(trainer.best_model(), out_path);
    }
  }
  if (!out_path.empty()) {
    hbeam::policy::save_model(trainer.model(), out_path + ".ckpt");
    hbeam::policy::save_model(trainer.best_model(), out_path);
  }
  return history;
}

int run_sweep(Options o, const hbeam::sim::CellParams& params) {
  const std::vector<double> lrs{1e-4, 5e-4, 1e-3};
  const std::vector<double> clips{0.1, 0.2, 0.3};
  const std::string log_path = o.log.value_or("docs/sweep_" + o.algo + ".csv");
  std::ofstream log(log_path);
  if (!log) fail("cannot write " + log_path);
  log << "lr,clip_eps,seed,last10_mean_reward\n";
  o.quiet = true;
  o.config.eval_every = 0;
  std::printf("%10s %8s %14s %10s\n", "lr", "clip", "last-10 reward", "sd");
  for (double lr : lrs) {
    for (double clip : clips) {
      std::vector<double> results;
      for (int s = 0; s < o.seeds; ++s) {
        Options run = o;
        run.config.actor_lr = lr;
        run.config.critic_lr = lr;
        run.config.clip_eps = clip;
        run.config.seed = o.config.seed + static_cast<std::uint64_t>(s);
        const auto history = train(run, params, "", nullptr);
        double sum = 0.0;
        int n = 0;
        for (std::size_t i = history.size() > 10 ? history.size() - 10 : 0; i < history.size(); ++i) {
          if (std::isfinite(history[i].mean_episode_reward)) {
            sum += history[i].mean_episode_reward;
            ++n;
          }
        }
        // An iteration with no finished episode has no reward; a run that never finishes one scores 0
        // as in the paper ("if training does not converge, the average reward is recorded as 0").
        const double mean = n > 0 ? sum / n : 0.0;
        results.push_back(mean);
        log << lr << ',' << clip << ',' << run.config.seed << ',' << mean << '\n';
        log.flush();
      }
      double mean = 0.0, sq = 0.0;
      for (double r : results) mean += r;
      mean /= static_cast<double>(results.size());
      for (double r : results) sq += (r - mean) * (r - mean);
      std::printf("%10.0e %8.2f %14.2f %10.2f\n", lr, clip, mean,
                  std::sqrt(sq / static_cast<double>(results.size())));
      std::fflush(stdout);
    }
  }
  std::printf("written %s\n", log_path.c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  Options o;
  try {
    o = parse(argc, argv);
  } catch (const hbeam::cli::ArgError& e) {
    fail(e.what());
  }
  try {
    o.config.validate();
    const auto params = o.cell ? hbeam::sim::CellParams::from_file(*o.cell) : hbeam::sim::CellParams{};
    if (o.sweep) return run_sweep(o, params);
    const std::string out = o.out.value_or("models/" + o.algo + ".hbm");
    const std::string log_path = o.log.value_or(out + ".csv");
    std::ofstream csv(log_path);
    if (!csv) fail("cannot write " + log_path);
    csv_header(csv);
    const std::string stem = log_path.ends_with(".csv") ? log_path.substr(0, log_path.size() - 4) : log_path;
    const std::string groups_path = stem + ".groups.csv";
    std::ofstream groups_csv(groups_path);
    if (!groups_csv) fail("cannot write " + groups_path);
    groups_csv << "iteration,env_steps,plates,episodes,mean_episode_reward,makespan_over_lb,success_rate\n";
    const auto history = train(o, params, out, &csv, &groups_csv);
    std::fprintf(stderr, "wrote %s (best validated model), %s.ckpt (last) and %s\n", out.c_str(), out.c_str(),
                 log_path.c_str());
  } catch (const std::exception& e) {
    fail(e.what());
  }
  return 0;
}
