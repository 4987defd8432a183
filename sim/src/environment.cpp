#include "hbeam/sim/environment.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "hbeam/sim/observation.hpp"

namespace hbeam::sim {
namespace {

// Moves y towards target by at most `step`.
double move_towards(double y, double target, double step) noexcept {
  if (y < target) return std::min(target, y + step);
  return std::max(target, y - step);
}

double clamp_action(double a) noexcept {
  if (!std::isfinite(a)) return 0.0;  // A broken policy output never moves a robot.
  return std::clamp(a, -1.0, 1.0);
}

}  // namespace

Environment::Environment(const CellParams& params) : params_(params) {
  params_.validate();
  job_.push_back(Plate{0, 0.0});
  state_ = initial_state(params_, job_);
  lb_steps_ = lower_bound_steps(params_, job_);
  potential_ = compute_potential();
  prev_potential_ = potential_;
}

void Environment::reset(const Job& job) {
  restore(job, initial_state(params_, job));
}

void Environment::restore(const Job& job, const CellState& state) {
  if (auto error = check_job(job, params_)) throw std::invalid_argument("Environment: " + *error);
  job_ = job;
  state_ = state;
  lb_steps_ = lower_bound_steps(params_, job_);
  potential_ = compute_potential();
  prev_potential_ = potential_;
}

void Environment::move_agents(const Actions& actions) noexcept {
  const double g_step = step_length(params_, kGripper);
  const double g_home = home_position(params_, kGripper);
  double& g = state_.y[kGripper];
  switch (state_.gripper_phase) {
    case GripperPhase::kCarrying: {
      const TrackRange range = track_range(params_, kGripper);
      g = std::clamp(g + clamp_action(actions[kGripper]) * g_step, range.min, range.max);
      break;
    }
    case GripperPhase::kGripping:
    case GripperPhase::kCooperating:
      ++state_.phase_steps;
      break;
    case GripperPhase::kReturning:
    case GripperPhase::kFinalReturn:
      g = move_towards(g, g_home, g_step);
      break;
    case GripperPhase::kDone:
      break;
  }
  const double w_step = step_length(params_, kW1);
  for (std::size_t w = kW1; w <= kW4; ++w) {
    double& y = state_.y[w];
    switch (state_.welder(w)) {
      case WelderPhase::kFree: {
        const TrackRange range = track_range(params_, w);
        y = std::clamp(y + clamp_action(actions[w]) * w_step, range.min, range.max);
        break;
      }
      case WelderPhase::kFinalReturn:
        y = move_towards(y, home_position(params_, w), w_step);
        break;
      case WelderPhase::kCooperating:
      case WelderPhase::kDone:
        break;
    }
  }
}

void Environment::advance_phases() noexcept {
  // Zero-length phases (a plate beside home, a robot already home) collapse within one step, so loop
  // until nothing changes; each pass changes at least one phase and there are few phases per plate.
  for (int pass = 0; pass < 8; ++pass) {
    bool changed = false;
    switch (state_.gripper_phase) {
      case GripperPhase::kGripping:
        if (state_.phase_steps >= params_.grip_steps) {
          state_.gripper_phase = GripperPhase::kCarrying;
          state_.phase_steps = 0;
          changed = true;
        }
        break;
      case GripperPhase::kCarrying:
        if (const auto coop = find_cooperation(params_, job_, state_)) {
          const auto plate = static_cast<std::size_t>(coop->plate);
          const auto welder = static_cast<std::size_t>(coop->welder);
          state_.y[kGripper] = job_[plate].y;  // The snap.
          state_.y[welder] = job_[plate].y;
          state_.plates[plate] = PlateStatus::kInProgress;
          state_.welder_phase[welder - 1] = WelderPhase::kCooperating;
          state_.gripper_phase = GripperPhase::kCooperating;
          state_.phase_steps = 0;
          state_.coop_plate = coop->plate;
          state_.coop_welder = coop->welder;
          changed = true;
        }
        break;
      case GripperPhase::kCooperating:
        if (state_.phase_steps >= params_.rivet_weld_steps) {
          state_.plates[static_cast<std::size_t>(state_.coop_plate)] = PlateStatus::kDone;
          state_.welder_phase[static_cast<std::size_t>(state_.coop_welder) - 1] = WelderPhase::kFree;
          ++state_.plates_done;
          state_.coop_plate = -1;
          state_.coop_welder = -1;
          state_.phase_steps = 0;
          if (pending_plates(job_, state_) > 0) {
            state_.gripper_phase = GripperPhase::kReturning;
          } else {
            state_.gripper_phase = GripperPhase::kFinalReturn;
            state_.welder_phase.fill(WelderPhase::kFinalReturn);
          }
          changed = true;
        }
        break;
      case GripperPhase::kReturning:
        if (has_arrived(params_, state_.y[kGripper], home_position(params_, kGripper))) {
          state_.y[kGripper] = home_position(params_, kGripper);
          state_.gripper_phase = GripperPhase::kGripping;
          state_.phase_steps = 0;
          changed = true;
        }
        break;
      case GripperPhase::kFinalReturn: {
        bool all_home = true;
        for (std::size_t a = 0; a < kAgentCount; ++a) {
          const double home = home_position(params_, a);
          if (has_arrived(params_, state_.y[a], home)) {
            state_.y[a] = home;
          } else {
            all_home = false;
          }
        }
        if (all_home) {
          state_.gripper_phase = GripperPhase::kDone;
          state_.welder_phase.fill(WelderPhase::kDone);
          state_.done = true;
          changed = true;
        }
        break;
      }
      case GripperPhase::kDone:
        break;
    }
    if (!changed) return;
  }
}

void Environment::count_waiting() noexcept {
  if (state_.gripper_phase == GripperPhase::kCarrying) {
    for (std::size_t i = 0; i < job_.size(); ++i) {
      if (state_.plates[i] == PlateStatus::kPending && has_arrived(params_, state_.y[kGripper], job_[i].y)) {
        ++state_.wait_steps;  // G holds a plate at a plate position and no welder is there.
        break;
      }
    }
  }
  for (std::size_t w = kW1; w <= kW4; ++w) {
    if (state_.welder(w) != WelderPhase::kFree) continue;
    for (std::size_t i = 0; i < job_.size(); ++i) {
      if (state_.plates[i] == PlateStatus::kPending && welder_can_serve(params_, w, job_[i]) &&
          has_arrived(params_, state_.y[w], job_[i].y)) {
        ++state_.wait_steps;  // A welder waits at a plate position for G.
        break;
      }
    }
  }
}

std::array<double, kAgentCount> Environment::compute_potential() const noexcept {
  const RewardParams& r = params_.reward;
  std::array<double, kAgentCount> phi{};
  const double inv_length = 1.0 / params_.beam_length;
  const double g = state_.y[kGripper];
  // G: the pending plate nearest it while it carries (the paper sums the distances to all of them,
  // which pulls G to their median, where there may be no plate). Moving towards the nearest keeps it
  // the nearest, so this target does not jump under the lowest-first rule.
  int target = -1;
  if (state_.gripper_phase == GripperPhase::kCarrying) {
    for (std::size_t i = 0; i < job_.size(); ++i) {
      if (state_.plates[i] != PlateStatus::kPending) continue;
      if (target < 0 || std::abs(job_[i].y - g) < std::abs(job_[static_cast<std::size_t>(target)].y - g))
        target = static_cast<int>(i);
    }
    if (target >= 0) {
      const double plate_y = job_[static_cast<std::size_t>(target)].y;
      phi[kGripper] = -r.gripper_distance_weight * std::abs(g - plate_y) * inv_length -
                      (has_arrived(params_, g, plate_y) ? 0.0 : r.arrival_weight);
    }
  }
  // Welders: per side, the next plate (G's target if on this side, else the pending plate nearest G's
  // home, where G's next trip starts) pulls the one welder that may serve it and is nearer; pulling
  // both, or pulling them to G as the paper does, would pull track mates into each other.
  const double home = home_position(params_, kGripper);
  for (int side = 0; side < 2; ++side) {
    int next = target >= 0 && job_[static_cast<std::size_t>(target)].side == side ? target : -1;
    if (next < 0) {
      for (std::size_t i = 0; i < job_.size(); ++i) {
        if (state_.plates[i] != PlateStatus::kPending || job_[i].side != side) continue;
        if (next < 0 || std::abs(job_[i].y - home) < std::abs(job_[static_cast<std::size_t>(next)].y - home))
          next = static_cast<int>(i);
      }
    }
    if (next < 0) continue;
    const Plate& plate = job_[static_cast<std::size_t>(next)];
    std::size_t server = 0;
    double distance = 0.0;
    for (std::size_t w = low_welder(side); w <= low_welder(side) + 1; ++w) {
      if (!welder_can_serve(params_, w, plate)) continue;
      const double d = std::abs(state_.y[w] - plate.y);
      if (server == 0 || d < distance) {
        server = w;
        distance = d;
      }
    }
    if (server != 0)
      phi[server] = -r.welder_distance_weight * distance * inv_length -
                    (has_arrived(params_, state_.y[server], plate.y) ? 0.0 : r.arrival_weight);
  }
  return phi;
}

StepResult Environment::rewards() const noexcept {
  const RewardParams& r = params_.reward;
  StepResult out;
  // Potential-based shaping (Ng, Harada, Russell 1999): along any episode its discounted sum from a
  // state s is -Phi(s) + gamma^n Phi(end), the same for every policy up to the last term, which is 0
  // at a success (no plate pending) and <= 0 otherwise. So the distances guide, but only the team
  // terms below decide which schedule is best, and failing can only cost more. Phi is the end state's
  // own, not 0, so that a trainer that bootstraps a time-out sees exact shaping too.
  for (std::size_t a = 0; a < kAgentCount; ++a) out.rewards[a] = r.gamma * potential_[a] - prev_potential_[a];
  for (std::size_t w = kW1; w <= kW4; ++w) {
    if (state_.welder(w) == WelderPhase::kCooperating) out.rewards[w] += r.cooperation_bonus;
  }
  const auto unfinished = static_cast<double>(job_.size()) - static_cast<double>(state_.plates_done);
  double team = -r.step_penalty - r.unfinished_plate_penalty * unfinished;
  for (double reward : out.rewards) team += reward;
  if (state_.collided) {
    // A crash ends the episode, so it is charged what the rest of it up to the limit would have cost
    // as well, undiscounted: ending an episode by colliding is never cheaper than running out of time.
    const double remaining = static_cast<double>(params_.max_steps - state_.step);
    team -= r.collision_penalty + remaining * (r.step_penalty + r.unfinished_plate_penalty * unfinished);
  }
  out.team_reward = team;
  out.done = state_.done;
  return out;
}

StepResult Environment::step(const Actions& actions) noexcept {
  if (state_.done) return StepResult{{}, 0.0, true};
  prev_potential_ = potential_;
  ++state_.step;
  move_agents(actions);
  advance_phases();
  if (has_collision(params_, state_)) {
    state_.collided = true;
    state_.done = true;
  } else if (!state_.done) {
    count_waiting();
    if (state_.step >= params_.max_steps) {
      state_.timed_out = true;
      state_.done = true;
    }
  }
  potential_ = compute_potential();
  return rewards();
}

std::array<float, kAgentCount> Environment::active_mask() const noexcept {
  std::array<float, kAgentCount> mask{};
  for (std::size_t a = 0; a < kAgentCount; ++a) mask[a] = is_active(state_, a) ? 1.0f : 0.0f;
  return mask;
}

void Environment::observe(std::size_t agent, std::span<float> out) const noexcept {
  build_observation(params_, job_, state_, agent, out);
}

void Environment::global_state(std::span<float> out) const noexcept {
  build_global_state(params_, job_, state_, out);
}

EpisodeResult Environment::result() const noexcept {
  EpisodeResult r;
  r.collision = state_.collided;
  r.timeout = state_.timed_out;
  r.success = state_.done && !state_.collided && !state_.timed_out;
  r.makespan_steps = state_.step;
  r.makespan_seconds = state_.step * params_.dt;
  r.lb_steps = lb_steps_;
  r.wait_steps = state_.wait_steps;
  r.plates_done = state_.plates_done;
  return r;
}

}  // namespace hbeam::sim
