#include "hbeam/daemon/progress_supervisor.hpp"

namespace hbeam::daemon {

std::string Supervision::stall_reason() const {
  std::string why = "no plate started or done for " + std::to_string(since_event) + " steps";
  if (expected_by >= 0) why += " (the lookahead expected one by plan step " + std::to_string(expected_by) + ")";
  return why;
}

void ProgressSupervisor::begin(int job_step, int next_event_step) noexcept {
  last_event_step_ = job_step;
  next_event_step_ = next_event_step;
  lost_steps_ = 0;
  held_ = 0;
  waiting_ = 0;
}

void ProgressSupervisor::on_plate_event(int job_step, std::uint64_t newest_tag) noexcept {
  last_event_step_ = job_step;
  // The lookahead's next event may have been this one: until a fresh prediction is in, no event is
  // expected by a given step (else a prediction made before this event would call the cell late).
  next_event_step_ = -1;
  tag_at_event_ = newest_tag;
  held_ = 0;
  waiting_ = 0;
}

void ProgressSupervisor::on_prediction(std::uint64_t tag, int next_event_step) noexcept {
  // Asked before the last event, an answer may expect that very event: its next event does not count.
  if (tag <= tag_at_event_ || next_event_step < 0) return;
  if (next_event_step_ < 0 || next_event_step < next_event_step_) next_event_step_ = next_event_step;
}

void ProgressSupervisor::restart_count(int job_step) noexcept {
  last_event_step_ = job_step;
  next_event_step_ = -1;
}

Supervision ProgressSupervisor::observe(int job_step, const CycleStep& step, int plan_step,
                                        int travel_steps) noexcept {
  Supervision out;
  if (step.held) ++held_;
  if (!step.advanced) ++waiting_;
  out.held = held_;
  out.waiting = waiting_;
  if (step.lost_agent >= 0) {
    out.lost_steps = ++lost_steps_;
    if (lost_steps_ == 1)
      out.verdict = Supervision::Verdict::kWaitBegins;
    else if (lost_steps_ == 2)
      out.verdict = Supervision::Verdict::kResync;
    else if (lost_steps_ > kLostLimit + travel_steps)
      out.verdict = Supervision::Verdict::kNotFollowing;
    else
      out.verdict = Supervision::Verdict::kWaiting;
    return out;
  }
  lost_steps_ = 0;
  out.since_event = job_step - last_event_step_;
  const bool late = next_event_step_ >= 0 && plan_step > next_event_step_ + kStallMargin;
  if (late) out.expected_by = next_event_step_;
  if (late || out.since_event > kStallLimit) out.verdict = Supervision::Verdict::kStalled;
  return out;
}

}  // namespace hbeam::daemon
