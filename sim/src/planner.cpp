#include "hbeam/sim/planner.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "hbeam/sim/cell_rules.hpp"

namespace hbeam::sim {
namespace {

// Keeps a waiting welder this far outside a plate's arrival window, so that G passing cannot start
// a cooperation there by accident.
constexpr double kWindowMargin = 0.02;

constexpr std::size_t kNone = std::numeric_limits<std::size_t>::max();

PlateStatus status_of(const CellState& state, const PlanStep& step) noexcept {
  return state.plates[static_cast<std::size_t>(step.plate)];
}

// Index of the first plan step whose plate is not done, or plan.count.
std::size_t current_step(const Plan& plan, const CellState& state) noexcept {
  std::size_t i = 0;
  while (i < plan.count && status_of(state, plan.steps[i]) == PlateStatus::kDone) ++i;
  return i;
}

// The y interval G may sweep while carrying towards the head plate (from home to it).
struct Sweep {
  double lo = 0.0;
  double hi = -1.0;  // Empty when hi < lo.
};

// Nearest point to `desired` in [lo, hi] that lies outside the arrival window of every pending plate
// of `side` inside G's sweep. Falls back to `desired` clamped when every candidate is blocked.
double avoid_windows(const CellParams& params, const Job& job, const CellState& state, int side,
                     const Sweep& sweep, double desired, double lo, double hi) noexcept {
  const double tol = params.arrival_tolerance;
  auto blocked = [&](double y) {
    for (std::size_t i = 0; i < job.size(); ++i) {
      const Plate& p = job[i];
      if (state.plates[i] != PlateStatus::kPending || p.side != side) continue;
      if (p.y < sweep.lo - tol || p.y > sweep.hi + tol) continue;
      if (std::abs(y - p.y) <= tol + kWindowMargin / 2) return true;
    }
    return false;
  };
  const double start = std::clamp(desired, lo, hi);
  if (!blocked(start)) return start;
  double best = start;
  double best_distance = std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i < job.size(); ++i) {
    const Plate& p = job[i];
    if (state.plates[i] != PlateStatus::kPending || p.side != side) continue;
    for (double edge : {p.y - tol - kWindowMargin, p.y + tol + kWindowMargin}) {
      if (edge < lo || edge > hi || blocked(edge)) continue;
      const double distance = std::abs(edge - desired);
      if (distance < best_distance) {
        best = edge;
        best_distance = distance;
      }
    }
  }
  return best;
}

}  // namespace

bool PlanExecutor::diverged(const Job& job, const CellState& state) const noexcept {
  std::size_t planned = 0;
  const std::size_t cur = current_step(plan_, state);
  for (std::size_t i = cur; i < plan_.count; ++i) {
    const PlateStatus status = status_of(state, plan_.steps[i]);
    if (status == PlateStatus::kDone) return true;
    if (status == PlateStatus::kInProgress && i != cur) return true;
  }
  for (std::size_t i = 0; i < plan_.count; ++i)
    planned += status_of(state, plan_.steps[i]) != PlateStatus::kDone;
  return planned != static_cast<std::size_t>(pending_plates(job, state)) + (state.coop_plate >= 0 ? 1u : 0u);
}

void PlanExecutor::decide(const CellParams& params, const Job& job, const CellState& state,
                          Actions& actions) const noexcept {
  actions.fill(0.0);
  const std::size_t cur = current_step(plan_, state);
  if (cur == plan_.count) return;
  // The head is the plate G is carrying to, or will carry to next once the current one is welded.
  const std::size_t head = status_of(state, plan_.steps[cur]) == PlateStatus::kPending ? cur : cur + 1;
  Sweep sweep;
  if (head < plan_.count) {
    const double head_y = job[static_cast<std::size_t>(plan_.steps[head].plate)].y;
    const double home = home_position(params, kGripper);
    sweep = {std::min(home, head_y), std::max(home, head_y)};
    if (state.gripper_phase == GripperPhase::kCarrying) {
      actions[kGripper] = action_towards(params, kGripper, state.y[kGripper], head_y);
    }
  }

  // Each welder's next step in the plan (kNone when it has no more plates).
  std::array<std::size_t, kAgentCount> next{kNone, kNone, kNone, kNone, kNone};
  for (std::size_t i = head; i < plan_.count; ++i) {
    auto& slot = next[static_cast<std::size_t>(plan_.steps[i].welder)];
    if (slot == kNone) slot = i;
  }

  std::array<double, kAgentCount> target{};
  std::array<std::size_t, 2> priority{kW1, kW3};
  for (int side = 0; side < 2; ++side) {
    const std::size_t low = low_welder(side);
    const std::size_t high = low + 1;
    // Priority: a welder that is welding stands still; otherwise the one whose plate comes first.
    std::size_t p = next[high] < next[low] ? high : low;
    if (state.welder(low) == WelderPhase::kCooperating) p = low;
    if (state.welder(high) == WelderPhase::kCooperating) p = high;
    const std::size_t o = track_mate(p);
    priority[static_cast<std::size_t>(side)] = p;

    auto desired_target = [&](std::size_t w) {
      if (state.welder(w) != WelderPhase::kFree) return state.y[w];
      if (next[w] == kNone) return home_position(params, w);
      return job[static_cast<std::size_t>(plan_.steps[next[w]].plate)].y;
    };
    const TrackRange p_range = track_range(params, p);
    const TrackRange o_range = track_range(params, o);
    double tp = desired_target(p);
    if (state.welder(p) == WelderPhase::kFree && next[p] != head) {
      tp = avoid_windows(params, job, state, side, sweep, tp, p_range.min, p_range.max);
    }
    // The mate keeps d_safe from the priority welder's target, further away if it must.
    double lo = o_range.min;
    double hi = o_range.max;
    if (is_high_welder(o)) {
      lo = std::max(lo, tp + params.safe_separation);
    } else {
      hi = std::min(hi, tp - params.safe_separation);
    }
    double to = desired_target(o);
    if (state.welder(o) == WelderPhase::kFree) {
      to = next[o] == head && to >= lo && to <= hi
               ? to
               : avoid_windows(params, job, state, side, sweep, to, lo, std::max(lo, hi));
    }
    target[p] = tp;
    target[o] = to;
  }
  for (std::size_t w = kW1; w <= kW4; ++w) {
    if (state.welder(w) == WelderPhase::kFree) actions[w] = action_towards(params, w, state.y[w], target[w]);
  }
  (void)keep_track_separation(params, job, state, actions, priority);
}

namespace {

// Cost of a plan: its simulated makespan, or more than any makespan when it fails.
int evaluate(const Environment& base, const Plan& plan) noexcept {
  Environment env = base;
  PlanExecutor executor;
  executor.set_plan(plan);
  Actions actions{};
  const int limit = env.params().max_steps;
  while (!env.done()) {
    if (executor.diverged(env.job(), env.state())) return 3 * limit;
    executor.decide(env.params(), env.job(), env.state(), actions);
    (void)env.step(actions);
  }
  const EpisodeResult result = env.result();
  if (result.collision) return 4 * limit;
  if (!result.success) return 2 * limit + (static_cast<int>(env.job().size()) - result.plates_done);
  return result.makespan_steps;
}

// Gives each plate of an order the welder that is nearest after serving the previous plates of its
// beam, keeping the low welder below the high one.
void assign_welders(const CellParams& params, const Job& job, const CellState& state, Plan& plan,
                    std::size_t fixed) noexcept {
  std::array<double, kAgentCount> at = state.y;
  for (std::size_t i = 0; i < plan.count; ++i) {
    PlanStep& step = plan.steps[i];
    const Plate& plate = job[static_cast<std::size_t>(step.plate)];
    if (i >= fixed) {
      const std::size_t low = low_welder(plate.side);
      const std::size_t high = low + 1;
      const bool low_ok = welder_can_serve(params, low, plate);
      const bool high_ok = welder_can_serve(params, high, plate);
      if (low_ok && high_ok) {
        // Serving from below needs the high welder out of the way above, and vice versa.
        const double low_cost =
            std::abs(at[low] - plate.y) + std::max(0.0, plate.y + params.safe_separation - at[high]);
        const double high_cost =
            std::abs(at[high] - plate.y) + std::max(0.0, at[low] - (plate.y - params.safe_separation));
        step.welder = static_cast<int>(high_cost < low_cost ? high : low);
      } else {
        step.welder = static_cast<int>(low_ok ? low : high);
      }
    }
    at[static_cast<std::size_t>(step.welder)] = plate.y;
  }
}

}  // namespace

Plan Planner::search(const CellParams& params, const Job& job, const CellState& state, int* makespan) const {
  Environment base(params);
  base.restore(job, state);

  // The plate being welded stays first with its welder; the pending plates are free to order.
  Plan seed;
  std::size_t fixed = 0;
  if (state.coop_plate >= 0) {
    seed.steps[seed.count++] = PlanStep{state.coop_plate, state.coop_welder};
    fixed = 1;
  }
  for (std::size_t i = 0; i < job.size(); ++i) {
    if (state.plates[i] == PlateStatus::kPending)
      seed.steps[seed.count++] = PlanStep{static_cast<int>(i), -1};
  }
  auto by_y = [&](const PlanStep& a, const PlanStep& b) {
    const Plate& pa = job[static_cast<std::size_t>(a.plate)];
    const Plate& pb = job[static_cast<std::size_t>(b.plate)];
    return pa.y != pb.y ? pa.y < pb.y : a.plate < b.plate;
  };

  int evaluations = 0;
  Plan best;
  int best_cost = std::numeric_limits<int>::max();
  auto consider = [&](const Plan& candidate) {
    ++evaluations;
    const int cost = evaluate(base, candidate);
    if (cost < best_cost) {
      best = candidate;
      best_cost = cost;
      return true;
    }
    return false;
  };

  // Start from ascending and descending y.
  Plan ascending = seed;
  std::sort(ascending.steps.begin() + static_cast<std::ptrdiff_t>(fixed),
            ascending.steps.begin() + static_cast<std::ptrdiff_t>(ascending.count), by_y);
  assign_welders(params, job, state, ascending, fixed);
  consider(ascending);
  Plan descending = seed;
  std::sort(descending.steps.begin() + static_cast<std::ptrdiff_t>(fixed),
            descending.steps.begin() + static_cast<std::ptrdiff_t>(descending.count),
            [&](const PlanStep& a, const PlanStep& b) { return by_y(b, a); });
  assign_welders(params, job, state, descending, fixed);
  consider(descending);

  // No plan can beat G's own remaining work.
  const int bound = state.step + remaining_lower_bound_steps(params, job, state);
  // First-improvement local search over welder flips, swaps and moves of one plate.
  bool improved = true;
  while (improved && best_cost > bound && evaluations < options_.max_evaluations) {
    improved = false;
    for (std::size_t i = fixed; i < best.count && !improved && evaluations < options_.max_evaluations; ++i) {
      Plan candidate = best;
      PlanStep& step = candidate.steps[i];
      const std::size_t mate = track_mate(static_cast<std::size_t>(step.welder));
      if (!welder_can_serve(params, mate, job[static_cast<std::size_t>(step.plate)])) continue;
      step.welder = static_cast<int>(mate);
      improved = consider(candidate);
    }
    for (std::size_t i = fixed; i < best.count && !improved && evaluations < options_.max_evaluations; ++i) {
      for (std::size_t j = i + 1; j < best.count && !improved && evaluations < options_.max_evaluations;
           ++j) {
        Plan candidate = best;
        std::swap(candidate.steps[i], candidate.steps[j]);
        improved = consider(candidate);
      }
    }
    for (std::size_t i = fixed; i < best.count && !improved && evaluations < options_.max_evaluations; ++i) {
      for (std::size_t j = fixed; j < best.count && !improved && evaluations < options_.max_evaluations;
           ++j) {
        if (j == i || j == i + 1) continue;  // Moving next to itself is a no-op or a swap.
        Plan candidate = best;
        const PlanStep moved = candidate.steps[i];
        if (j < i) {
          std::copy_backward(candidate.steps.begin() + static_cast<std::ptrdiff_t>(j),
                             candidate.steps.begin() + static_cast<std::ptrdiff_t>(i),
                             candidate.steps.begin() + static_cast<std::ptrdiff_t>(i + 1));
          candidate.steps[j] = moved;
        } else {
          std::copy(candidate.steps.begin() + static_cast<std::ptrdiff_t>(i + 1),
                    candidate.steps.begin() + static_cast<std::ptrdiff_t>(j),
                    candidate.steps.begin() + static_cast<std::ptrdiff_t>(i));
          candidate.steps[j - 1] = moved;
        }
        improved = consider(candidate);
      }
    }
  }
  if (makespan != nullptr) *makespan = best_cost;
  return best;
}

void Planner::reset(const CellParams& params, const Job& job, const CellState& state) {
  executor_.set_plan(search(params, job, state));
  has_plan_ = true;
}

void Planner::resync(const CellParams& params, const Job& job, const CellState& state) {
  if (!has_plan_ || executor_.diverged(job, state)) reset(params, job, state);
}

void Planner::decide(const CellParams& params, const Job& job, const CellState& state,
                     Actions& actions) noexcept {
  try {
    if (executor_.diverged(job, state)) executor_.set_plan(search(params, job, state));
    executor_.decide(params, job, state, actions);
  } catch (...) {
    actions.fill(0.0);  // Cannot happen with a validated job; standing still is the safe answer.
  }
}

}  // namespace hbeam::sim
