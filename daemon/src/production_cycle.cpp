#include "hbeam/daemon/production_cycle.hpp"

#include <algorithm>
#include <cmath>

#include "hbeam/sim/cell_rules.hpp"

namespace hbeam::daemon {

namespace p = hbeam::protocol;

namespace {

// Positions are sent as doubles and a station lands exactly on its target, so a followed plan
// matches to rounding.
constexpr double kSamePosition = 1e-6;

}  // namespace

ProductionCycle::ProductionCycle(const sim::CellParams& params, const sim::Job& job, const sim::CellState& start)
    : params_(params), env_(params) {
  env_.restore(job, start);
  history_.fill(env_.state());
  oldest_ = env_.state().step;
}

std::pair<p::ProgramKind, int> ProductionCycle::expected_program(const sim::CellParams&, const sim::CellState& s,
                                                                 std::size_t agent) noexcept {
  if (agent == sim::kGripper) {
    if (s.gripper_phase == sim::GripperPhase::kGripping) return {p::ProgramKind::kGrip, s.phase_steps};
    if (s.gripper_phase == sim::GripperPhase::kCooperating) return {p::ProgramKind::kRivet, s.phase_steps};
    return {p::ProgramKind::kNone, 0};
  }
  if (s.gripper_phase == sim::GripperPhase::kCooperating && s.coop_welder == static_cast<int>(agent))
    return {p::ProgramKind::kWeld, s.phase_steps};
  return {p::ProgramKind::kNone, 0};
}

bool ProductionCycle::matches(const sim::CellState& s, std::size_t agent, const StationView& v) const noexcept {
  const auto [kind, steps] = expected_program(params_, s, agent);
  const bool exact = std::abs(v.y - s.y[agent]) <= kSamePosition;
  // A survivor of a resync runs its own program to its end: any step of it, or done.
  if (excused_[agent] && kind != p::ProgramKind::kNone)
    return exact && (v.program == kind || v.program == p::ProgramKind::kNone);
  if (kind != p::ProgramKind::kNone && steps >= 1) {
    if (!exact) return false;
    // A program runs on its station's clock, which may lead the plan's (the fastest station's, or a
    // mate held in SAFE for a few steps): a lead of up to kProgramLead steps, or done that early.
    const int total = kind == p::ProgramKind::kGrip ? params_.grip_steps : params_.rivet_weld_steps;
    if (v.program == kind) return v.program_step >= steps && v.program_step <= steps + kProgramLead;
    return v.program == p::ProgramKind::kNone && steps + kProgramLead >= total;
  }
  // At the plan's position, or inside its arrival window and closing in (the snap is the station's:
  // a program that follows an arrival starts in the window and lands the base on the target).
  if (v.program == p::ProgramKind::kNone) {
    if (exact) return true;
    // The window only where the plan snapped: a timed phase's place, or home at the end.
    const bool snapped = kind != p::ProgramKind::kNone ||
                         ((s.gripper_phase == sim::GripperPhase::kFinalReturn ||
                           s.gripper_phase == sim::GripperPhase::kDone) &&
                          s.y[agent] == sim::home_position(params_, agent));
    return snapped && v.target_y == s.y[agent] && sim::has_arrived(params_, v.y, s.y[agent]);
  }
  // A program started on arrival and not yet stepped.
  return kind != p::ProgramKind::kNone && v.program == kind && v.program_step == 0 && exact;
}

void ProductionCycle::queue_events(const sim::CellState& before, const sim::CellState& after) noexcept {
  auto push = [&](CycleEvent::Kind kind, int plate, int welder) {
    if (pending_count_ < pending_.size()) pending_[pending_count_++] = {kind, plate, welder, after.step};
  };
  for (std::size_t i = 0; i < env_.job().size(); ++i) {
    const int plate = static_cast<int>(i);
    if (before.plates[i] == sim::PlateStatus::kPending && after.plates[i] != sim::PlateStatus::kPending)
      push(CycleEvent::Kind::kPlateStart, plate, after.coop_plate == plate ? after.coop_welder : before.coop_welder);
    if (before.plates[i] != sim::PlateStatus::kDone && after.plates[i] == sim::PlateStatus::kDone)
      push(CycleEvent::Kind::kPlateDone, plate, before.coop_plate == plate ? before.coop_welder : after.coop_welder);
  }
}

void ProductionCycle::plan_intents(const std::array<StationView, sim::kAgentCount>& live, CycleStep& out) noexcept {
  const sim::CellState& s = env_.state();
  for (std::size_t a = 0; a < sim::kAgentCount; ++a) {
    StationIntent& intent = out.intents[a];
    const auto [kind, steps] = expected_program(params_, s, a);
    if (kind != p::ProgramKind::kNone && steps >= 1) {
      if (excused_[a]) continue;  // its own program, still running or done
      // Away from the phase's place (a resync kept the plan's place for a station that stopped on
      // its way there): sent there; the program waits for the arrival (the motion queue).
      if (live[a].program == p::ProgramKind::kNone && live[a].target_y != s.y[a]) intent.move_to = s.y[a];
      // A program is sent once per timed phase (also when a catch-up step passed its first step); a
      // refused one is sent again (forget_sent).
      const int phase_start = s.step - steps;
      const bool retry = retry_idle_[a] && live[a].program == p::ProgramKind::kNone && steps <= 3;
      if (sent_phase_[a] != phase_start || retry) {
        sent_phase_[a] = phase_start;
        retry_idle_[a] = false;
        intent.program = kind;
        intent.plate_id = kind == p::ProgramKind::kGrip ? static_cast<std::uint32_t>(s.plates_done + 1)
                                                        : static_cast<std::uint32_t>(s.coop_plate + 1);
      }
      continue;
    }
    // A motion the environment drives (going home) is sent whole: the station's kinematics are the
    // plan's, so it keeps the plan's pace whatever the control loop's timing.
    // It is sent once the plan has taken its first step, not in the step the phase began (the base
    // has not moved yet there; sent then, it would run a step ahead of the plan).
    auto homing = [a](const sim::CellState& x) {
      return a == sim::kGripper ? x.gripper_phase == sim::GripperPhase::kReturning ||
                                      x.gripper_phase == sim::GripperPhase::kFinalReturn
                                : x.welder(a) == sim::WelderPhase::kFinalReturn;
    };
    // Under way: the plan's last step was already the environment's move home (the step a phase
    // began in moved the agent by the policy's action, or not at all).
    const int k = s.step;
    const sim::CellState* prev = k - 1 >= oldest_ ? &history_[static_cast<std::size_t>(k - 1) % kHistory] : nullptr;
    const bool under_way = homing(s) && prev != nullptr && homing(*prev) && prev->y[a] != s.y[a];
    const double target = under_way ? sim::home_position(params_, a) : s.y[a];
    if (live[a].target_y != target) intent.move_to = target;
  }
}

bool ProductionCycle::take_step(const sim::Actions& actions) noexcept {
  const sim::CellState before = env_.state();
  sim::Actions shielded = actions;
  (void)sim::shield_actions(params_, env_.job(), before, shielded);
  (void)env_.step(shielded);
  if (env_.state().collided) {
    // The plan's own collision check: the step is not taken and nothing moves.
    env_.restore(env_.job(), before);
    return false;
  }
  const sim::CellState& after = env_.state();
  for (std::size_t a = 0; a < sim::kAgentCount; ++a)
    if (expected_program(params_, after, a).first == p::ProgramKind::kNone) excused_[a] = false;
  history_[static_cast<std::size_t>(after.step) % kHistory] = after;
  oldest_ = std::max(oldest_, after.step - static_cast<int>(kHistory) + 1);
  queue_events(before, after);
  return true;
}

CycleStep ProductionCycle::step(const std::array<StationView, sim::kAgentCount>& live,
                                sim::Controller& controller, int elapsed) noexcept {
  CycleStep out;
  // Steps the cell ran without a new command (a late control step): the policy's agents held still.
  elapsed = std::clamp(elapsed, 0, static_cast<int>(kHistory) - 1);
  for (int e = 1; e < elapsed && !env_.done(); ++e) {
    if (!take_step(sim::Actions{})) {
      out.collision = true;
      return out;
    }
    ++out.caught_up;
  }
  const int k = env_.state().step;
  // Where each station is along the plan: the newest recent plan state it matches.
  int confirmed = k;
  int policy_lag = 0;  // the most a station the policy moves trails
  for (std::size_t a = 0; a < sim::kAgentCount; ++a) {
    int found = -1;
    for (int m = k; m >= oldest_ && m > k - static_cast<int>(kHistory); --m) {
      if (matches(history_[static_cast<std::size_t>(m) % kHistory], a, live[a])) {
        found = m;
        break;
      }
    }
    // In transit: a station that got the newest target before it ran the step before (two plan
    // steps within one of its own) is on its way, between the two states, a step behind.
    if (found < 0 && k - 1 >= oldest_) {
      const double from = history_[static_cast<std::size_t>(k - 1) % kHistory].y[a];
      const double to = env_.state().y[a];
      const double y = live[a].y;
      if (live[a].program == p::ProgramKind::kNone && live[a].target_y == to &&
          y >= std::min(from, to) - kSamePosition && y <= std::max(from, to) + kSamePosition)
        found = k - 1;
    }
    if (found < 0) {
      if (out.lost_agent < 0) out.lost_agent = static_cast<int>(a);
      confirmed = -1;
    } else {
      confirmed = std::min(confirmed, found);
      if (sim::is_active(env_.state(), a)) policy_lag = std::max(policy_lag, k - found);
    }
  }
  out.lag = confirmed < 0 ? k - oldest_ : k - confirmed;
  if (out.lost_agent < 0) travel_steps_ = 0;

  // Events the stations have all reached, in plan order.
  std::size_t released = 0;
  while (confirmed >= 0 && released < pending_count_ && pending_[released].plan_step <= confirmed &&
         out.event_count < out.events.size()) {
    out.events[out.event_count++] = pending_[released++];
  }
  std::move(pending_.begin() + static_cast<std::ptrdiff_t>(released),
            pending_.begin() + static_cast<std::ptrdiff_t>(pending_count_), pending_.begin());
  pending_count_ -= released;

  if (env_.done()) {
    const sim::CellState& s = env_.state();
    if (!finished_ && confirmed == k && pending_count_ == 0 && !s.collided && !s.timed_out &&
        out.event_count < out.events.size()) {
      finished_ = true;
      out.events[out.event_count++] = {CycleEvent::Kind::kJobDone, -1, -1, k};
    }
    plan_intents(live, out);
    return out;
  }
  if (out.lost_agent >= 0 || elapsed == 0) {
    plan_intents(live, out);  // the plan waits, re-sending what the stations should be doing
    return out;
  }

  // Time flows in the plan as on the cell (a running program does not wait): a station that trails
  // is waited for by a step in which the policy's agents hold still.
  sim::Actions actions{};
  // Only a trailing station the policy moves makes it wait (it would decide from where that station
  // is not yet); one trailing in a program or on its way home only delays the events it confirms.
  out.held = policy_lag >= kMaxLag;
  if (!out.held) controller.decide(params_, env_.job(), env_.state(), actions);
  if (!take_step(actions)) {
    out.collision = true;
    return out;
  }
  out.advanced = true;
  plan_intents(live, out);
  return out;
}

void ProductionCycle::forget_sent(std::size_t agent) noexcept {
  if (agent < sim::kAgentCount) sent_phase_[agent] = -1;
}

void ProductionCycle::retry_when_idle(std::size_t agent) noexcept {
  if (agent < sim::kAgentCount) retry_idle_[agent] = true;
}

void ProductionCycle::resync(const std::array<StationView, sim::kAgentCount>& live) noexcept {
  sim::CellState s = env_.state();
  if (s.done) return;
  sent_phase_.fill(-1);  // a program the plan restarts is sent again
  travel_steps_ = 0;
  for (std::size_t a = 0; a < sim::kAgentCount; ++a) {
    // An agent in a timed phase keeps the plan's position (the plate, or home): it is sent there
    // and the plan waits for it (a restarted station may be anywhere).
    if (expected_program(params_, s, a).first == p::ProgramKind::kNone) {
      s.y[a] = live[a].y;
    } else {
      travel_steps_ = std::max(travel_steps_, sim::steps_to_arrive(params_, s.y[a] - live[a].y,
                                                                   sim::step_length(params_, a)));
    }
  }
  // A timed phase the plan is in goes on from where its stations are. When a station lost its
  // program (it restarted), the phase starts again: that program runs again from its start, and a
  // station still running its own (the mate of a cooperation) finishes it, excused from the plan's
  // count, and is not sent it again. So a plate is riveted or welded again, never skipped.
  excused_.fill(false);
  // Mates that ran apart (one held in SAFE a while) go on from the one behind; the other leads.
  int running_step = -1;
  bool lost = false;
  for (std::size_t a = 0; a < sim::kAgentCount; ++a) {
    const auto [kind, steps] = expected_program(params_, s, a);
    if (kind == p::ProgramKind::kNone || steps < 1) continue;
    if (live[a].program == kind) {
      const int q = live[a].program_step;
      running_step = running_step < 0 ? q : std::min(running_step, q);
    } else if (steps + kProgramLead < (kind == p::ProgramKind::kGrip ? params_.grip_steps : params_.rivet_weld_steps)) {
      lost = true;  // not running and not near its end: lost with a restart
    }
  }
  if (lost) {
    for (std::size_t a = 0; a < sim::kAgentCount; ++a) {
      const auto [kind, steps] = expected_program(params_, s, a);
      excused_[a] = kind != p::ProgramKind::kNone && steps >= 1 && live[a].program == kind;
    }
    s.phase_steps = 0;
  } else if (running_step >= 0) {
    s.phase_steps = running_step;
  }
  try {
    env_.restore(env_.job(), s);
  } catch (...) {
    return;  // the job was valid when the cycle was made; nothing to re-base otherwise
  }
  history_.fill(env_.state());
  oldest_ = env_.state().step;
}

}  // namespace hbeam::daemon
