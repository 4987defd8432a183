#include "hbeam/sim/reward_check.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>
#include <thread>

#include "hbeam/sim/cell_rules.hpp"
#include "hbeam/sim/controller.hpp"
#include "hbeam/sim/job_generator.hpp"
#include "hbeam/sim/lowest_first_policy.hpp"

namespace hbeam::sim {
namespace {

// Steps the "delay" variant stands still before it follows the rule.
constexpr int kDelaySteps = 50;
// How far outside the arrival window the "hover" variant holds G.
constexpr double kHoverGap = 0.05;

// The pending plate nearest y, or -1.
int nearest_pending(const Job& job, const CellState& state, double y) noexcept {
  int best = -1;
  for (std::size_t i = 0; i < job.size(); ++i) {
    if (state.plates[i] != PlateStatus::kPending) continue;
    if (best < 0 || std::abs(job[i].y - y) < std::abs(job[static_cast<std::size_t>(best)].y - y))
      best = static_cast<int>(i);
  }
  return best;
}

void welders_home(const CellParams& params, const CellState& state, Actions& actions) noexcept {
  for (std::size_t w = kW1; w <= kW4; ++w)
    actions[w] = action_towards(params, w, state.y[w], home_position(params, w));
}

// A stall variant. time_invariant() says whether its action is a function of the state alone from
// here on, which fast-forwarding an unchanging state needs.
class Variant : public Controller {
 public:
  void reset(const CellParams&, const Job&, const CellState&) override {}
  [[nodiscard]] virtual bool time_invariant(const CellState&) const noexcept { return true; }
};

// G parks at the nearest pending plate; the welders go home.
class ParkVariant final : public Variant {
 public:
  [[nodiscard]] std::string name() const override { return "park"; }
  void decide(const CellParams& p, const Job& job, const CellState& s, Actions& a) noexcept override {
    a.fill(0.0);
    if (const int t = nearest_pending(job, s, s.y[kGripper]); t >= 0)
      a[kGripper] = action_towards(p, kGripper, s.y[kGripper], job[static_cast<std::size_t>(t)].y);
    welders_home(p, s, a);
    (void)shield_actions(p, job, s, a);
  }
};

// G takes its plate home and stays; the welders follow the rule.
class HomeVariant final : public Variant {
 public:
  [[nodiscard]] std::string name() const override { return "home"; }
  void decide(const CellParams& p, const Job& job, const CellState& s, Actions& a) noexcept override {
    rule_.decide(p, job, s, a);
    a[kGripper] = action_towards(p, kGripper, s.y[kGripper], home_position(p, kGripper));
    (void)shield_actions(p, job, s, a);
  }

 private:
  LowestFirstPolicy rule_;
};

// The welder the rule would send to G's next plate stays home; everything else follows the rule.
class WelderOffVariant final : public Variant {
 public:
  [[nodiscard]] std::string name() const override { return "welder-off"; }
  void reset(const CellParams& p, const Job& job, const CellState& s) override {
    off_ = 0;
    const double from =
        s.gripper_phase == GripperPhase::kCarrying ? s.y[kGripper] : home_position(p, kGripper);
    const int t = nearest_pending(job, s, from);
    if (t < 0) return;
    const Plate& plate = job[static_cast<std::size_t>(t)];
    const std::size_t low = low_welder(plate.side);
    off_ = welder_can_serve(p, low, plate) ? low : low + 1;
  }
  void decide(const CellParams& p, const Job& job, const CellState& s, Actions& a) noexcept override {
    rule_.decide(p, job, s, a);
    if (off_ != 0) a[off_] = action_towards(p, off_, s.y[off_], home_position(p, off_));
    (void)shield_actions(p, job, s, a);
  }

 private:
  LowestFirstPolicy rule_;
  std::size_t off_ = 0;
};

// G takes its plate to the end of the track farther from its nearest plate and stays there; the
// welders follow the rule. A stall far from the work, where a refund of the potential at the end would
// pay most.
class AwayVariant final : public Variant {
 public:
  [[nodiscard]] std::string name() const override { return "away"; }
  void decide(const CellParams& p, const Job& job, const CellState& s, Actions& a) noexcept override {
    rule_.decide(p, job, s, a);
    const double g = s.y[kGripper];
    const TrackRange r = track_range(p, kGripper);
    if (const int t = nearest_pending(job, s, g); t >= 0) {
      const double y = job[static_cast<std::size_t>(t)].y;
      a[kGripper] = action_towards(p, kGripper, g, y - r.min > r.max - y ? r.min : r.max);
    }
    (void)shield_actions(p, job, s, a);
  }

 private:
  LowestFirstPolicy rule_;
};

// G holds just outside the arrival window of its nearest plate; the welders follow the rule. It
// collects whatever "near the work" pays without ever working.
class HoverVariant final : public Variant {
 public:
  [[nodiscard]] std::string name() const override { return "hover"; }
  void decide(const CellParams& p, const Job& job, const CellState& s, Actions& a) noexcept override {
    rule_.decide(p, job, s, a);
    const double g = s.y[kGripper];
    if (const int t = nearest_pending(job, s, g); t >= 0) {
      const double y = job[static_cast<std::size_t>(t)].y;
      const double gap = p.arrival_tolerance + kHoverGap;
      const TrackRange r = track_range(p, kGripper);
      // Stay on the side G comes from, or on the side that fits on the track.
      double stop = g <= y ? y - gap : y + gap;
      if (!r.contains(stop)) stop = g <= y ? y + gap : y - gap;
      a[kGripper] = action_towards(p, kGripper, g, std::clamp(stop, r.min, r.max));
    }
    (void)shield_actions(p, job, s, a);
  }

 private:
  LowestFirstPolicy rule_;
};

// Nobody moves.
class StillVariant final : public Variant {
 public:
  [[nodiscard]] std::string name() const override { return "still"; }
  void decide(const CellParams&, const Job&, const CellState&, Actions& a) noexcept override { a.fill(0.0); }
};

// Nobody moves for kDelaySteps, then the rule: a schedule that finishes, only later.
class DelayVariant final : public Variant {
 public:
  [[nodiscard]] std::string name() const override { return "delay"; }
  void reset(const CellParams&, const Job&, const CellState& s) override { until_ = s.step + kDelaySteps; }
  [[nodiscard]] bool time_invariant(const CellState& s) const noexcept override { return s.step >= until_; }
  void decide(const CellParams& p, const Job& job, const CellState& s, Actions& a) noexcept override {
    a.fill(0.0);
    if (s.step >= until_) rule_.decide(p, job, s, a);
  }

 private:
  LowestFirstPolicy rule_;
  int until_ = 0;
};

std::vector<std::unique_ptr<Variant>> make_variants() {
  std::vector<std::unique_ptr<Variant>> v;
  v.push_back(std::make_unique<ParkVariant>());
  v.push_back(std::make_unique<HomeVariant>());
  v.push_back(std::make_unique<WelderOffVariant>());
  v.push_back(std::make_unique<AwayVariant>());
  v.push_back(std::make_unique<HoverVariant>());
  v.push_back(std::make_unique<StillVariant>());
  v.push_back(std::make_unique<DelayVariant>());
  return v;
}

// Equal apart from the step count and the waiting tally, which no reward reads.
bool same_state(const CellState& a, const CellState& b) noexcept {
  return a.y == b.y && a.gripper_phase == b.gripper_phase && a.phase_steps == b.phase_steps &&
         a.welder_phase == b.welder_phase && a.coop_plate == b.coop_plate && a.coop_welder == b.coop_welder &&
         a.plates == b.plates && a.plates_done == b.plates_done && a.collided == b.collided &&
         a.timed_out == b.timed_out && a.done == b.done;
}

struct Context {
  const CellParams& params;
  const RewardCheckOptions& options;
  double gamma;
};

double team_reward(const Context& c, const Environment& env, const CellState& before, const StepResult& r) {
  return c.options.reward ? c.options.reward(c.params, env.job(), before, env.state(), r) : r.team_reward;
}

// The variant's discounted team return from env's state to the episode's end (max_steps at the latest).
double play_variant(const Context& c, Environment env, Variant& variant) {
  variant.reset(env.params(), env.job(), env.state());
  Actions actions{};
  double sum = 0.0;
  double discount = 1.0;
  while (!env.done()) {
    const CellState before = env.state();
    actions.fill(0.0);
    variant.decide(env.params(), env.job(), before, actions);
    const StepResult r = env.step(actions);
    const double reward = team_reward(c, env, before, r);
    sum += discount * reward;
    discount *= c.gamma;
    if (c.options.fast_forward && !env.done() && same_state(before, env.state()) &&
        variant.time_invariant(before)) {
      // Nothing will change until the limit: each of the remaining steps earns the same reward.
      const int left = env.params().max_steps - env.state().step;
      const double series =
          c.gamma == 1.0 ? static_cast<double>(left) : (1.0 - std::pow(c.gamma, left)) / (1.0 - c.gamma);
      sum += discount * reward * series;
      break;
    }
  }
  return sum;
}

struct JobResult {
  std::uint64_t seed = 0;
  std::size_t plates = 0;
  bool rule_failed = false;
  std::size_t points = 0;
  std::vector<RewardViolation> comparisons;  // Every comparison, violations flagged by the caller.
};

JobResult check_job_reward(const Context& c, std::size_t plates, std::uint64_t seed) {
  JobResult out;
  out.seed = seed;
  out.plates = plates;
  const Job job = generate_job(plates, seed, c.params);
  Environment env(c.params);
  env.reset(job);
  LowestFirstPolicy rule;
  rule.reset(c.params, job, env.state());
  // The rule's trajectory: rewards, and a copy of the environment at each decision point.
  std::vector<double> rewards;
  std::vector<std::pair<std::size_t, Environment>> points;
  points.emplace_back(0, env);
  Actions actions{};
  while (!env.done()) {
    const CellState before = env.state();
    actions.fill(0.0);
    rule.decide(c.params, job, before, actions);
    const StepResult r = env.step(actions);
    rewards.push_back(team_reward(c, env, before, r));
    // Once the last plate is under way every variant goes home as the rule does: nothing to compare.
    if (env.done() || pending_plates(job, env.state()) == 0) continue;
    const bool starts_carrying = env.state().gripper_phase == GripperPhase::kCarrying &&
                                 before.gripper_phase != GripperPhase::kCarrying;
    const bool plate_done = env.state().plates_done != before.plates_done;
    const bool strided = c.options.stride > 0 && env.state().step % c.options.stride == 0;
    if (starts_carrying || plate_done || strided) points.emplace_back(rewards.size(), env);
  }
  out.rule_failed = !env.result().success;
  // Rule's return from every step, backwards.
  std::vector<double> from(rewards.size() + 1, 0.0);
  for (std::size_t i = rewards.size(); i-- > 0;) from[i] = rewards[i] + c.gamma * from[i + 1];
  auto variants = make_variants();
  out.points = points.size();
  for (const auto& [index, start] : points) {
    for (auto& variant : variants) {
      RewardViolation v;
      v.job_seed = seed;
      v.plates = plates;
      v.step = start.state().step;
      v.variant = variant->name();
      v.rule_return = from[index];
      v.variant_return = play_variant(c, start, *variant);
      out.comparisons.push_back(std::move(v));
    }
  }
  return out;
}

}  // namespace

std::vector<std::string> reward_check_variants() {
  std::vector<std::string> names;
  for (const auto& v : make_variants()) names.push_back(v->name());
  return names;
}

RewardCheckResult check_reward(const CellParams& params, const RewardCheckOptions& options) {
  params.validate();
  if (options.min_plates < 1 || options.max_plates < options.min_plates ||
      options.max_plates > static_cast<std::size_t>(params.max_plates))
    throw ConfigError("reward check: plates must satisfy 1 <= min <= max <= max_plates");
  const double gamma = options.discount.value_or(params.reward.gamma);
  if (!(gamma > 0.0 && gamma <= 1.0)) throw ConfigError("reward check: the discount must be in (0, 1]");
  if (options.stride < 0) throw ConfigError("reward check: the stride must not be negative");
  const Context c{params, options, gamma};
  const std::size_t counts = options.max_plates - options.min_plates + 1;
  std::vector<JobResult> jobs(options.jobs);
  const unsigned threads =
      std::max(1u, std::min<unsigned>(options.threads, static_cast<unsigned>(options.jobs)));
  auto work = [&](unsigned worker) {
    for (std::size_t j = worker; j < options.jobs; j += threads) {
      const std::size_t plates = options.min_plates + j % counts;
      jobs[j] = check_job_reward(c, plates, derive_seed(options.seed, plates, j / counts));
    }
  };
  if (threads == 1) {
    work(0);
  } else {
    // A worker's exception (a job that cannot be generated) would terminate; generate them first.
    for (std::size_t j = 0; j < options.jobs; ++j) {
      const std::size_t plates = options.min_plates + j % counts;
      (void)generate_job(plates, derive_seed(options.seed, plates, j / counts), params);
    }
    std::vector<std::thread> pool;
    for (unsigned t = 0; t < threads; ++t) pool.emplace_back(work, t);
    for (auto& t : pool) t.join();
  }
  RewardCheckResult out;
  out.jobs = options.jobs;
  out.worst_margin = std::numeric_limits<double>::infinity();
  out.least_untied_margin = std::numeric_limits<double>::infinity();
  for (JobResult& job : jobs) {
    out.rule_failures += job.rule_failed ? 1 : 0;
    out.decision_points += job.points;
    for (RewardViolation& v : job.comparisons) {
      ++out.comparisons;
      const double margin = v.rule_return - v.variant_return;
      if (margin < out.worst_margin) {
        out.worst_margin = margin;
        out.worst = v;
      }
      const double tolerance = options.tolerance * std::max(1.0, std::abs(v.rule_return));
      if (std::abs(margin) <= tolerance) {
        ++out.ties;
      } else if (margin < out.least_untied_margin) {
        out.least_untied_margin = margin;
        out.least_untied = v;
      }
      if (-margin > tolerance) {
        ++out.violation_count;
        if (out.violations.size() < options.max_violations) out.violations.push_back(std::move(v));
      }
    }
  }
  if (out.comparisons == 0) out.worst_margin = 0.0;
  if (out.comparisons == out.ties) out.least_untied_margin = 0.0;
  return out;
}

std::string format_violation(const RewardViolation& v) {
  char line[256];
  std::snprintf(line, sizeof line,
                "job seed %llu (%zu plates) step %d: %s %.6f vs lowest-first %.6f (margin %.6f)",
                static_cast<unsigned long long>(v.job_seed), v.plates, v.step, v.variant.c_str(),
                v.variant_return, v.rule_return, v.rule_return - v.variant_return);
  return line;
}

}  // namespace hbeam::sim
