#include "hbeam/sim/controller.hpp"

#include <algorithm>
#include <cmath>

#include "hbeam/sim/cell_rules.hpp"

namespace hbeam::sim {

EpisodeResult run_episode(Environment& env, Controller& controller, const Job& job) {
  env.reset(job);
  controller.reset(env.params(), env.job(), env.state());
  Actions actions{};
  // step() ends the episode by max_steps at the latest, so this loop is bounded.
  while (!env.done()) {
    actions.fill(0.0);
    controller.decide(env.params(), env.job(), env.state(), actions);
    (void)env.step(actions);
  }
  return env.result();
}

double action_towards(const CellParams& params, std::size_t agent, double y, double target) noexcept {
  return std::clamp((target - y) / step_length(params, agent), -1.0, 1.0);
}

bool keep_track_separation(const CellParams& params, const CellState& state, Actions& actions,
                           const std::array<std::size_t, 2>& priority) noexcept {
  const double step = step_length(params, kW1);
  const double d = params.safe_separation;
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
    auto next = [&](std::size_t a, bool free, const TrackRange& r) {
      return free ? std::clamp(state.y[a] + std::clamp(actions[a], -1.0, 1.0) * step, r.min, r.max) : state.y[a];
    };
    double yp = next(p, p_free, p_range);
    double yo = next(o, o_free, o_range);
    if (dir * (yo - yp) >= d) continue;
    // The mate gives way if it can.
    const double wanted = yp + dir * d;
    if (o_free && std::abs(wanted - state.y[o]) <= step && o_range.contains(wanted)) {
      yo = wanted;
    } else {
      yo = o_free ? std::clamp(state.y[o] + dir * step, o_range.min, o_range.max) : state.y[o];
      if (p_free) yp = std::clamp(yo - dir * d, std::max(p_range.min, state.y[p] - step),
                                  std::min(p_range.max, state.y[p] + step));
    }
    if (p_free) actions[p] = (yp - state.y[p]) / step;
    if (o_free) actions[o] = (yo - state.y[o]) / step;
    if (dir * (yo - yp) < d - kTolerance) safe = false;
  }
  return safe;
}

}  // namespace hbeam::sim
