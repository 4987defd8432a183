#include "hbeam/sim/controller.hpp"

#include <algorithm>
#include <cmath>
#include <optional>

#include "hbeam/sim/cell_rules.hpp"

namespace hbeam::sim {

EpisodeResult run_episode(Environment& env, Controller& controller, const Job& job, double* team_return) {
  env.reset(job);
  controller.reset(env.params(), env.job(), env.state());
  Actions actions{};
  double sum = 0.0;
  // step() ends the episode by max_steps at the latest, so this loop is bounded.
  while (!env.done()) {
    actions.fill(0.0);
    controller.decide(env.params(), env.job(), env.state(), actions);
    sum += env.step(actions).team_reward;
  }
  if (team_return != nullptr) *team_return = sum;
  return env.result();
}

double action_towards(const CellParams& params, std::size_t agent, double y, double target) noexcept {
  return std::clamp((target - y) / step_length(params, agent), -1.0, 1.0);
}

namespace {

// Where G may be when this step's cooperation check runs, if one can start this step at all.
std::optional<double> gripper_at_check(const CellParams& params, const CellState& state,
                                       const Actions& actions) noexcept {
  if (state.gripper_phase == GripperPhase::kCarrying) {
    const TrackRange r = track_range(params, kGripper);
    const double a = std::isfinite(actions[kGripper]) ? std::clamp(actions[kGripper], -1.0, 1.0) : 0.0;
    return std::clamp(state.y[kGripper] + a * step_length(params, kGripper), r.min, r.max);
  }
  if (state.gripper_phase == GripperPhase::kGripping && state.phase_steps + 1 >= params.grip_steps) {
    return state.y[kGripper];
  }
  return std::nullopt;
}

// The position a welder may end the step at once the arrival snap is counted: y itself, or the y of
// a pending plate that it and G will both have arrived at, whichever lies further in direction dir.
double snap_reach(const CellParams& params, const Job& job, const CellState& state,
                  std::optional<double> gripper, std::size_t welder, double y, double dir) noexcept {
  double reach = y;
  if (!gripper) return reach;
  for (std::size_t i = 0; i < job.size(); ++i) {
    if (state.plates[i] != PlateStatus::kPending || !welder_can_serve(params, welder, job[i])) continue;
    if (!has_arrived(params, *gripper, job[i].y)) continue;
    if (has_arrived(params, y, job[i].y) && dir * (job[i].y - reach) > 0.0) reach = job[i].y;
  }
  return reach;
}

}  // namespace

bool keep_track_separation(const CellParams& params, const Job& job, const CellState& state, Actions& actions,
                           const std::array<std::size_t, 2>& priority) noexcept {
  const double step = step_length(params, kW1);
  // Rounding of y + a * step must not turn an exact d_safe into a collision (which has kTolerance).
  const double d = params.safe_separation - kTolerance / 2;
  const double slack = params.arrival_tolerance + 0.01;  // Clears a plate's arrival window.
  const std::optional<double> gripper = gripper_at_check(params, state, actions);
  bool safe = true;
  for (int side = 0; side < 2; ++side) {
    const std::size_t low = low_welder(side);
    const std::size_t p = (priority[static_cast<std::size_t>(side)] == low + 1) ? low + 1 : low;
    const std::size_t o = track_mate(p);
    const double dir = is_high_welder(o) ? 1.0 : -1.0;  // o must stay at p + dir * d or beyond.
    const bool p_free = state.welder(p) == WelderPhase::kFree;
    const bool o_free = state.welder(o) == WelderPhase::kFree;
    const TrackRange p_range = track_range(params, p);
    const TrackRange o_range = track_range(params, o);
    auto reachable = [&](std::size_t a, bool free, const TrackRange& r, double y) {
      return free ? r.contains(y) && std::abs(y - state.y[a]) <= step + kTolerance : y == state.y[a];
    };
    auto next = [&](std::size_t a, bool free, const TrackRange& r) {
      return free ? std::clamp(state.y[a] + std::clamp(actions[a], -1.0, 1.0) * step, r.min, r.max)
                  : state.y[a];
    };
    // Separation after the step, snaps included: p's reach towards o, o's reach towards p.
    auto separation = [&](double yp, double yo) {
      return dir * (snap_reach(params, job, state, gripper, o, yo, -dir) -
                    snap_reach(params, job, state, gripper, p, yp, dir));
    };
    double yp = next(p, p_free, p_range);
    double yo = next(o, o_free, o_range);
    bool fixed = separation(yp, yo) >= d;
    // The mate gives way if it can; else it backs off as far as it can and p holds back.
    const double reach_p = snap_reach(params, job, state, gripper, p, yp, dir);
    for (double candidate :
         {reach_p + dir * params.safe_separation, reach_p + dir * (params.safe_separation + slack)}) {
      if (fixed) break;
      if (reachable(o, o_free, o_range, candidate) && separation(yp, candidate) >= d) {
        yo = candidate;
        fixed = true;
        break;
      }
    }
    if (!fixed) {
      yo = o_free ? std::clamp(state.y[o] + dir * step, o_range.min, o_range.max) : state.y[o];
      const double reach_o = snap_reach(params, job, state, gripper, o, yo, -dir);
      for (double candidate : {reach_o - dir * params.safe_separation,
                               reach_o - dir * (params.safe_separation + slack), state.y[p]}) {
        if (reachable(p, p_free, p_range, candidate) && separation(candidate, yo) >= d) {
          yp = candidate;
          fixed = true;
          break;
        }
      }
    }
    // The mates' stations step on their own clocks: within the step either may have arrived while
    // the other has not moved yet. So a welder closing in on its mate keeps d_safe from where the
    // mate is now as well (the transit envelope SafetyGuard checks on the live cell): one that
    // pushes its mate aside follows it a step behind, never in lockstep at d_safe.
    const double y_p = state.y[p];
    const double y_o = state.y[o];
    if (dir * (yp - y_p) > 0.0) {
      const double limit = y_o - dir * params.safe_separation;
      yp = dir > 0.0 ? std::max(y_p, std::min(yp, limit)) : std::min(y_p, std::max(yp, limit));
    }
    if (dir * (yo - y_o) < 0.0) {
      const double limit = y_p + dir * params.safe_separation;
      yo = dir > 0.0 ? std::min(y_o, std::max(yo, limit)) : std::max(y_o, std::min(yo, limit));
    }
    auto envelope = [&] { return std::min({separation(yp, yo), separation(yp, y_o), separation(y_p, yo)}); };
    if (envelope() < d) {
      // A snap on arrival brings them nearer than the positions: the one closing in holds.
      if (dir * (yp - y_p) > 0.0) yp = y_p;
      if (dir * (yo - y_o) < 0.0) yo = y_o;
      if (envelope() < d) fixed = false;
    }
    if (p_free) actions[p] = (yp - state.y[p]) / step;
    if (o_free) actions[o] = (yo - state.y[o]) / step;
    if (!fixed) safe = false;
  }
  return safe;
}

bool shield_actions(const CellParams& params, const Job& job, const CellState& state,
                    Actions& actions) noexcept {
  std::array<std::size_t, 2> priority{};
  const double g = state.y[kGripper];
  for (int side = 0; side < 2; ++side) {
    const std::size_t low = low_welder(side);
    std::size_t keeps_motion = std::abs(state.y[low + 1] - g) < std::abs(state.y[low] - g) ? low + 1 : low;
    // The beam's plate nearest a carrying G: if only the farther welder may weld it, that one has the
    // right of way, or a welder parked at its track's end beside a plate just past it holds off the
    // only welder that can serve it.
    if (state.gripper_phase == GripperPhase::kCarrying) {
      const Plate* nearest = nullptr;
      for (std::size_t i = 0; i < job.size(); ++i) {
        if (state.plates[i] != PlateStatus::kPending || job[i].side != side) continue;
        if (nearest == nullptr || std::abs(job[i].y - g) < std::abs(nearest->y - g)) nearest = &job[i];
      }
      const std::size_t mate = track_mate(keeps_motion);
      if (nearest != nullptr && !welder_can_serve(params, keeps_motion, *nearest) &&
          welder_can_serve(params, mate, *nearest))
        keeps_motion = mate;
    }
    priority[static_cast<std::size_t>(side)] = keeps_motion;
  }
  return keep_track_separation(params, job, state, actions, priority);
}

}  // namespace hbeam::sim
