#include "hbeam/daemon/active_job.hpp"

#include <algorithm>
#include <cstddef>

#include "hbeam/sim/cell_rules.hpp"

namespace hbeam::daemon {

using nlohmann::json;

const char* to_string(sim::GripperPhase phase) noexcept {
  switch (phase) {
    case sim::GripperPhase::kGripping: return "gripping";
    case sim::GripperPhase::kCarrying: return "carrying";
    case sim::GripperPhase::kCooperating: return "cooperating";
    case sim::GripperPhase::kReturning: return "returning";
    case sim::GripperPhase::kFinalReturn: return "final_return";
    case sim::GripperPhase::kDone: return "done";
  }
  return "?";
}

namespace {

// The slots of a job of n plates: its plates pending, the rest done (sim's convention for unused slots).
std::array<sim::PlateStatus, sim::kMaxPlates> pending_plates(std::size_t n) {
  std::array<sim::PlateStatus, sim::kMaxPlates> plates{};
  for (std::size_t i = 0; i < plates.size(); ++i) plates[i] = i < n ? sim::PlateStatus::kPending : sim::PlateStatus::kDone;
  return plates;
}

}  // namespace

ActiveJob ActiveJob::fresh(const sim::Job& job, std::optional<std::uint64_t> seed, const sim::CellParams& params) {
  ActiveJob j;
  j.job = job;
  j.seed = seed;
  j.lb_steps = sim::lower_bound_steps(params, job);
  j.start.plates = pending_plates(job.size());
  j.plates = j.start.plates;
  return j;
}

ActiveJob ActiveJob::resumed(const JobRow& row, std::vector<int>& lost_plates) {
  ActiveJob j;
  j.id = row.id;
  j.job = row.job();
  j.seed = row.seed;
  j.lb_steps = row.lb_steps;
  j.predicted_steps = row.predicted_steps;
  std::array<sim::PlateStatus, sim::kMaxPlates> plates = pending_plates(j.job.size());
  for (const PlateRow& pr : row.plates) {
    if (pr.index < 0 || static_cast<std::size_t>(pr.index) >= j.job.size()) continue;  // the record checks this
    if (pr.status == "done") {
      plates[static_cast<std::size_t>(pr.index)] = sim::PlateStatus::kDone;
      ++j.plates_done;
      j.step = std::max(j.step, pr.done_step);
    } else if (pr.status == "in_progress") {
      lost_plates.push_back(pr.index);
    }
  }
  j.start.plates = plates;
  j.start.plates_done = j.plates_done;
  j.plates = plates;
  return j;
}

int ActiveJob::remaining_steps() const noexcept {
  return std::max(0, eta_makespan_steps - (cycle ? cycle->plan_step() : 0));
}

JobProgress ActiveJob::progress_figures(double dt, double time_scale) const noexcept {
  JobProgress p;
  p.id = id;
  p.plates_done = plates_done;
  p.plates_total = static_cast<int>(job.size());
  p.steps = step;
  p.lb_steps = lb_steps;
  p.predicted_steps = predicted_steps;
  p.eta_s = remaining_steps() * dt / time_scale;
  return p;
}

json ActiveJob::status_json(double dt, double time_scale) const {
  const int in_progress = in_progress_plate >= 0 ? 1 : 0;
  const sim::CellState& plan = cycle ? cycle->state() : start;
  json plate_list = json::array();
  for (std::size_t p = 0; p < job.size(); ++p) {
    const sim::PlateStatus ps = plates[p];  // as the stations confirmed them, not the plan's
    const char* status = ps == sim::PlateStatus::kDone         ? "done"
                         : ps == sim::PlateStatus::kInProgress ? "in_progress"
                                                               : "pending";
    plate_list.push_back({{"y", job[p].y}, {"side", job[p].side}, {"status", status}});
  }
  return {{"id", id},
          {"plates_total", job.size()},
          {"plates_done", plates_done},
          {"plates_in_progress", in_progress},
          {"plates_pending", static_cast<int>(job.size()) - plates_done - in_progress},
          {"step", step},
          {"plan_step", cycle ? cycle->plan_step() : 0},
          {"planning", !cycle.has_value()},
          {"lb_steps", lb_steps},
          {"predicted_steps", predicted_steps},
          {"eta_makespan_steps", eta_makespan_steps},
          {"eta_s", remaining_steps() * dt / time_scale},
          {"gripper_phase", to_string(plan.gripper_phase)},
          {"plates", plate_list}};
}

}  // namespace hbeam::daemon
