// hbeam-train: trains rMAPPO, MAPPO, MADDPG or MASAC on the work cell environment and writes a model file,
// a CSV log of every iteration, a JSON note of the run and periodic checkpoints; --sweep runs the paper's
// figure 10 grid.

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "hbeam/clients/arg_walker.hpp"
#include "hbeam/policy/mappo_trainer.hpp"
#include "hbeam/policy/model_file.hpp"
#include "hbeam/policy/off_policy_trainer.hpp"
#include "hbeam/sim/reward_check.hpp"
#include <nlohmann/json.hpp>

namespace {

using hbeam::policy::IterationStats;
using hbeam::policy::MappoTrainer;
using hbeam::policy::OffPolicyAlgorithm;
using hbeam::policy::OffPolicyConfig;
using hbeam::policy::OffPolicyTrainer;
using hbeam::policy::TrainerConfig;

constexpr const char* kUsage =
    "usage: hbeam-train --algo rmappo|mappo|maddpg|masac [--plates A-B] [--seed S] [--out FILE] [--steps N]\n"
    "                   [--log FILE] [--envs N] [--threads T] [--lr X] [--critic-lr X] [--clip E]\n"
    "                   [--entropy X] [--epochs K] [--mini-batches M] [--hidden H] [--adam]\n"
    "                   [--eval-every K] [--eval-jobs N] [--checkpoint-every K] [--cell FILE]\n"
    "                   [--init MODEL] [--imitate K] [--rmsprop] [--target-kl X] [--train-limit X]\n"
    "                   [--curriculum A-B,C-D,...] [--log-std-init X] [--log-std-min X]\n"
    "                   [--anneal-log-std X] [--anneal-from F] [--input-std-floor X]\n"
    "                   [--batch N] [--buffer N] [--warmup N] [--update-every N] [--tau X] [--gamma X]\n"
    "                   [--alpha X] [--reward-scale X] [--noise X] [--critic-hidden H] [--quiet]\n"
    "       hbeam-train --sweep [--algo ...] [--plates A-B] [--steps N] [--seeds K] [--log FILE]\n"
    "       hbeam-train --check-reward [--jobs N] [--cell FILE]   no stall may out-earn the lowest-first\n"
    "                  rule (README, Rewards); exit 0 if none does, 1 if one does\n"
    "  --steps N       environment steps to train for (default 2000000)\n"
    "  --out FILE      model file (default models/<algo>.hbm); the best validated model is kept\n"
    "  --log FILE      CSV log of every iteration (default <out>.csv); <out>.json notes the run\n"
    "  --threads T     worker threads; 1 makes a run deterministic for its seed (default 2)\n"
    "  --init MODEL    continue from a model file (a curriculum stage); optimiser state restarts\n"
    "  --eval-jobs N   validation jobs per plate count; the best validated model is the one written\n"
    "  --imitate K     the first K iterations clone the lowest-first rule (DAgger: the rule drives a\n"
    "                  share of the steps falling from all to none) instead of PPO; PPO follows\n"
    "  --rmsprop       RMSprop (the paper's option, with a 100-update lr warm-up) instead of Adam\n"
    "  --target-kl X   an iteration's PPO epochs stop once a mini-batch's approx KL exceeds X\n"
    "                  (default 0.02; 0: never)\n"
    "  --train-limit X training episodes are cut, and bootstrapped, after X times their job's LB\n"
    "                  steps (default 3; 0: only the cell's max_steps, a terminal failure)\n"
    "  --curriculum A-B,C-D,...  plate ranges trained in turn, equal shares of --steps, in one run\n"
    "                  (normaliser, optimiser and value statistics carry over); replaces --plates\n"
    "  --log-std-init X  initial log std of the actions (default 0, std 1)\n"
    "  --log-std-min X  floor of the log std (default -2.3, std 0.1; at most --log-std-init)\n"
    "  --input-std-floor X  floor of the input normaliser's std (default 1: no feature amplified)\n"
    "  --anneal-log-std X  from --anneal-from F of the run (default 0.75) the log std is capped, the\n"
    "                  cap falling linearly to X (at least --log-std-min) at the end (default: off)\n"
    "  maddpg, masac (off-policy; --lr, --critic-lr, --hidden, --envs, --eval-* apply too):\n"
    "  --batch N       transitions per gradient update (default 256)\n"
    "  --buffer N      replay capacity in joint transitions (default 200000)\n"
    "  --warmup N      first N steps take uniform random actions, no update (default 10000)\n"
    "  --update-every N  environment steps per gradient update (default 32)\n"
    "  --tau X         target soft-update rate (default 0.005)\n"
    "  --gamma X       discount, at most the reward's shaping gamma (default: that gamma, 0.995)\n"
    "  --alpha X       MASAC initial temperature, tuned automatically after (default 0.1)\n"
    "  --reward-scale X  reward multiplier for the critic (default 0.1)\n"
    "  --noise X       MADDPG exploration noise std (default 0.1)\n"
    "  --critic-hidden H  critic width (default 128)\n"
    "  --sweep         initial learning rate x clip epsilon grid, several seeds, reporting the mean\n"
    "                  reward of the last 10 iterations (the paper's figure 10)\n";

[[noreturn]] void fail(const std::string& message) {
  std::cerr << "hbeam-train: " << message << "\n";
  std::exit(2);
}

struct Options {
  TrainerConfig config;
  OffPolicyConfig off;
  std::string algo = "rmappo";
  std::optional<std::string> out;
  std::optional<std::string> log;
  std::optional<std::string> cell;
  std::optional<std::string> init;
  int checkpoint_every = 25;
  bool sweep = false;
  int seeds = 3;
  bool quiet = false;
  std::optional<double> gamma;      // given explicitly
  std::optional<double> actor_lr;   // given explicitly
  std::optional<double> critic_lr;  // given explicitly
  std::optional<int> hidden;        // given explicitly
  std::vector<std::string> argv;    // the command line, for the run's note
  [[nodiscard]] bool off_policy() const { return algo == "maddpg" || algo == "masac"; }
};

Options parse(int argc, char** argv) {
  Options o;
  o.argv.assign(argv, argv + argc);
  hbeam::clients::ArgWalker args(argc, argv);
  while (args.next()) {
    if (args.is("--algo")) {
      o.algo = args.value();
      if (o.algo != "rmappo" && o.algo != "mappo" && o.algo != "maddpg" && o.algo != "masac")
        fail("--algo takes rmappo, mappo, maddpg or masac (got '" + o.algo + "')");
    } else if (args.is("--plates")) {
      const auto range = args.plates(hbeam::sim::kMaxPlates);
      o.config.min_plates = range.min;
      o.config.max_plates = range.max;
    } else if (args.is("--seed")) {
      o.config.seed = args.whole<std::uint64_t>(0, 1ULL << 62);
    } else if (args.is("--out")) {
      o.out = args.value();
    } else if (args.is("--log")) {
      o.log = args.value();
    } else if (args.is("--init")) {
      o.init = args.value();
    } else if (args.is("--cell")) {
      o.cell = args.value();
    } else if (args.is("--steps")) {
      o.config.total_steps = args.whole<std::int64_t>(1, std::int64_t{1} << 40);
    } else if (args.is("--envs")) {
      o.config.envs = args.whole<int>(1, 1024);
    } else if (args.is("--threads")) {
      o.config.threads = args.whole<unsigned>(1, 64);
    } else if (args.is("--lr")) {
      o.config.actor_lr = args.number();
      o.config.critic_lr = o.config.actor_lr;
      o.actor_lr = o.config.actor_lr;
      o.critic_lr = o.config.actor_lr;
    } else if (args.is("--critic-lr")) {
      o.config.critic_lr = args.number();
      o.critic_lr = o.config.critic_lr;
    } else if (args.is("--clip")) {
      o.config.clip_eps = args.number();
    } else if (args.is("--entropy")) {
      o.config.entropy_coef = args.number();
    } else if (args.is("--epochs")) {
      o.config.ppo_epochs = args.whole<int>(1, 100);
    } else if (args.is("--mini-batches")) {
      o.config.mini_batches = args.whole<int>(1, 1000);
    } else if (args.is("--hidden")) {
      o.config.hidden = args.whole<int>(1, 1024);
      o.hidden = o.config.hidden;
    } else if (args.is("--adam")) {
      o.config.adam = true;
    } else if (args.is("--rmsprop")) {
      o.config.adam = false;
    } else if (args.is("--target-kl")) {
      o.config.target_kl = args.number();
    } else if (args.is("--train-limit")) {
      o.config.train_step_limit_factor = args.number();
    } else if (args.is("--log-std-init")) {
      o.config.log_std_init = args.number();
    } else if (args.is("--log-std-min")) {
      o.config.log_std_min = args.number();
    } else if (args.is("--input-std-floor")) {
      o.config.input_std_floor = args.number();
    } else if (args.is("--anneal-log-std")) {
      o.config.anneal_log_std_to = args.number();
    } else if (args.is("--anneal-from")) {
      o.config.anneal_from = args.number();
    } else if (args.is("--curriculum")) {
      const std::string& text = args.value();
      o.config.curriculum.clear();
      for (std::size_t at = 0; at <= text.size();) {
        const std::size_t comma = std::min(text.find(',', at), text.size());
        const auto range =
            hbeam::clients::parse_plates(text.substr(at, comma - at), "--curriculum", hbeam::sim::kMaxPlates);
        o.config.curriculum.push_back({range.min, range.max});
        at = comma + 1;
      }
      o.config.min_plates = o.config.curriculum.back().min_plates;
      o.config.max_plates = o.config.curriculum.back().max_plates;
    } else if (args.is("--eval-every")) {
      o.config.eval_every = args.whole<int>(0, 1'000'000);
    } else if (args.is("--eval-jobs")) {
      o.config.eval_jobs = args.whole<std::size_t>(1, 10'000);
    } else if (args.is("--imitate")) {
      o.config.imitation_iterations = args.whole<int>(0, 1'000'000);
    } else if (args.is("--checkpoint-every")) {
      o.checkpoint_every = args.whole<int>(0, 1'000'000);
    } else if (args.is("--sweep")) {
      o.sweep = true;
    } else if (args.is("--seeds")) {
      o.seeds = args.whole<int>(1, 100);
    } else if (args.is("--batch")) {
      o.off.batch_size = args.whole<int>(1, 65'536);
    } else if (args.is("--buffer")) {
      o.off.buffer_capacity = args.whole<std::int64_t>(1, 10'000'000);
    } else if (args.is("--warmup")) {
      o.off.warmup_steps = args.whole<std::int64_t>(0, std::int64_t{1} << 40);
    } else if (args.is("--update-every")) {
      o.off.update_every = args.whole<int>(1, 1'000'000);
    } else if (args.is("--tau")) {
      o.off.tau = args.number();
    } else if (args.is("--gamma")) {
      o.gamma = args.number();
    } else if (args.is("--alpha")) {
      o.off.initial_alpha = args.number();
    } else if (args.is("--reward-scale")) {
      o.off.reward_scale = args.number();
    } else if (args.is("--noise")) {
      o.off.exploration_std = args.number();
    } else if (args.is("--critic-hidden")) {
      o.off.critic_hidden = args.whole<int>(1, 1024);
    } else if (args.is("--quiet")) {
      o.quiet = true;
    } else if (args.is("--help") || args.is("-h")) {
      std::cout << kUsage;
      std::exit(0);
    } else {
      args.unknown();
    }
  }
  o.config.recurrent = o.algo == "rmappo";
  if (o.gamma) o.config.gamma = *o.gamma;
  // The off-policy learners take the shared settings from the same flags.
  o.off.algorithm = o.algo == "maddpg" ? OffPolicyAlgorithm::maddpg : OffPolicyAlgorithm::masac;
  o.off.min_plates = o.config.min_plates;
  o.off.max_plates = o.config.max_plates;
  o.off.seed = o.config.seed;
  o.off.envs = o.config.envs;
  o.off.total_steps = o.config.total_steps;
  o.off.threads = o.config.threads;
  o.off.eval_every = o.config.eval_every;
  o.off.eval_jobs = o.config.eval_jobs;
  if (o.actor_lr) o.off.actor_lr = *o.actor_lr;
  if (o.critic_lr) o.off.critic_lr = *o.critic_lr;
  if (o.hidden) o.off.hidden = *o.hidden;
  if (o.gamma) o.off.gamma = *o.gamma;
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
         "eval_success_rate,imitation,temperature\n";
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
  out << ',' << (s.imitation ? 1 : 0) << ',' << s.temperature << '\n';
  out.flush();
}

// The trainer of the chosen algorithm.
std::unique_ptr<hbeam::policy::Trainer> make_trainer(const Options& o, const hbeam::sim::CellParams& params) {
  if (o.off_policy()) {
    if (o.init) fail("--init continues rmappo or mappo runs only");
    return std::make_unique<OffPolicyTrainer>(o.off, params);
  }
  auto trainer = std::make_unique<MappoTrainer>(o.config, params);
  if (o.init) trainer->load(hbeam::policy::load_model(*o.init));
  return trainer;
}

// The run's note next to the model: what was run, on what budget, in how long.
void write_note(const Options& o, const std::string& out_path, const IterationStats& last, double seconds,
                bool done) {
  nlohmann::json note;
  note["algo"] = o.algo;
  note["argv"] = o.argv;
  note["seed"] = o.config.seed;
  note["plates"] = {o.config.min_plates, o.config.max_plates};
  note["env_steps"] = last.env_steps;
  note["iterations"] = last.iteration;
  note["wall_seconds"] = seconds;
  note["threads"] = o.config.threads;
  note["finished"] = done;
  std::ofstream f(out_path + ".json");
  if (!f) fail("cannot write " + out_path + ".json");
  f << note.dump(2) << "\n";
}

// Trains one configuration; returns the per-iteration stats.
std::vector<IterationStats> train(const Options& o, const hbeam::sim::CellParams& params,
                                  const std::string& out_path, std::ostream* csv,
                                  std::ostream* groups_csv = nullptr) {
  const auto owned = make_trainer(o, params);
  hbeam::policy::Trainer& trainer = *owned;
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
      write_note(o, out_path, s, elapsed, false);
    }
  }
  if (!out_path.empty()) {
    hbeam::policy::save_model(trainer.model(), out_path + ".ckpt");
    hbeam::policy::save_model(trainer.best_model(), out_path);
    if (!history.empty()) {
      write_note(o, out_path, history.back(),
                 std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(), true);
    }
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

// --check-reward [--jobs N] [--cell FILE]: the reward check of issue #15 (sim/reward_check.hpp).
int check_reward_main(int argc, char** argv) {
  hbeam::sim::RewardCheckOptions options;
  std::optional<std::string> cell;
  try {
    hbeam::clients::ArgWalker args(argc, argv);
    while (args.next()) {
      if (args.is("--check-reward")) continue;
      if (args.is("--jobs")) {
        options.jobs = args.whole<std::size_t>(1, 1'000'000);
      } else if (args.is("--cell")) {
        cell = args.value();
      } else {
        fail("--check-reward takes only --jobs N and --cell FILE (got '" + args.arg() + "')");
      }
    }
  } catch (const hbeam::clients::ArgError& e) {
    fail(e.what());
  }
  try {
    const auto params = cell ? hbeam::sim::CellParams::from_file(*cell) : hbeam::sim::CellParams{};
    options.threads = 2;
    const auto start = std::chrono::steady_clock::now();
    const hbeam::sim::RewardCheckResult r = hbeam::sim::check_reward(params, options);
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    for (const auto& v : r.violations)
      std::printf("violation: %s\n", hbeam::sim::format_violation(v).c_str());
    std::string variants;
    for (const auto& name : hbeam::sim::reward_check_variants())
      variants += (variants.empty() ? "" : ", ") + name;
    std::printf(
        "reward check (gamma %g): %zu jobs of %zu-%zu plates (the rule failed %zu), %zu decision points, "
        "%zu comparisons with %s: %zu violations, %zu ties, worst margin %.3g (%.3g untied) in %.1f s\n",
        params.reward.gamma, r.jobs, options.min_plates, options.max_plates, r.rule_failures,
        r.decision_points, r.comparisons, variants.c_str(), r.violation_count, r.ties, r.worst_margin,
        r.least_untied_margin, seconds);
    std::printf("closest: %s\n", hbeam::sim::format_violation(r.worst).c_str());
    std::printf("closest not tied: %s\n", hbeam::sim::format_violation(r.least_untied).c_str());
    return r.ok() ? 0 : 1;
  } catch (const std::exception& e) {
    fail(e.what());
  }
}

}  // namespace

int main(int argc, char** argv) {
  for (int i = 1; i < argc; ++i) {
    if (std::string(argv[i]) == "--check-reward") return check_reward_main(argc, argv);
  }
  Options o;
  try {
    o = parse(argc, argv);
  } catch (const hbeam::clients::ArgError& e) {
    fail(e.with_usage(kUsage));
  }
  try {
    o.config.validate();
    if (o.off_policy()) {
      if (o.sweep) fail("--sweep is the rmappo/mappo grid of figure 10");
      o.off.validate();
    }
    const auto params = o.cell ? hbeam::sim::CellParams::from_file(*o.cell) : hbeam::sim::CellParams{};
    // The reward's shaping is potential-based for its own gamma: a learner that discounts less still
    // cannot gain by stalling, one that discounts less steeply can (the reward check shows both).
    if (!o.gamma) {
      o.config.gamma = params.reward.gamma;
      o.off.gamma = params.reward.gamma;
    } else if (*o.gamma > params.reward.gamma) {
      fail("--gamma " + std::to_string(*o.gamma) + " is above the reward's shaping gamma " +
           std::to_string(params.reward.gamma) + " (reward.gamma in the cell file): stalling could pay");
    }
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
