#include "hbeam/daemon/job_journal.hpp"

#include <spdlog/spdlog.h>

namespace hbeam::daemon {

using nlohmann::json;

JobJournal::JobJournal(ProductionRecord& record, const std::array<std::string, sim::kAgentCount>& station_names,
                       double dt)
    : record_(record), names_(station_names), dt_(dt) {}

namespace {
constexpr std::size_t kMaxWaiting = 4096;  // a disk that hangs: the oldest events go (the record has them)
}  // namespace

void JobJournal::emit(json event) {
  event["t"] = unix_now();
  const std::uint64_t seq = record_.commit_seq();
  if (pending_.empty() && record_.durable_seq() >= seq) {
    if (sink_) sink_(event);
    return;
  }
  if (pending_.size() >= kMaxWaiting) {
    spdlog::warn("events: {} wait for the record's disk; the oldest is dropped", pending_.size());
    pending_.pop_front();
  }
  pending_.emplace_back(seq, std::move(event));
}

void JobJournal::on_durable(std::uint64_t seq) {
  while (!pending_.empty() && pending_.front().first <= seq) {
    const json event = std::move(pending_.front().second);
    pending_.pop_front();
    if (sink_) sink_(event);
  }
}

std::error_code JobJournal::create_job(ActiveJob& j, const std::string& controller) {
  return record_.create_job(j.job, j.seed, j.lb_steps, 0, controller, j.id);
}

void JobJournal::job_started(const ActiveJob& j, const std::string& controller) {
  (void)record_.add_event(j.id, "job.start", -1, j.job.to_json().dump());
  spdlog::info("job {}: {} plates, LB {} steps, controller {}", j.id, j.job.size(), j.lb_steps, controller);
  emit({{"event", "job.start"}, {"job", j.id}, {"plates", j.job.size()}});
}

void JobJournal::job_restarted(const ActiveJob& j) {
  if (auto ec = record_.note_restart(j.id, j.step))
    spdlog::error("job {}: cannot record the restart: {}", j.id, ec.message());
  spdlog::warn("job {}: found unfinished in the record ({} of {} plates done); paused until job.resume", j.id,
               j.plates_done, j.job.size());
  (void)record_.add_event(j.id, "job.restart", -1, json{{"plates_done", j.plates_done}}.dump());
}

void JobJournal::plan_begun(const ActiveJob& j, const std::string& controller) {
  if (auto ec = record_.set_predicted_steps(j.id, j.predicted_steps))
    spdlog::error("job {}: cannot record its prediction: {}", j.id, ec.message());
  if (j.predicted_steps > 0)
    spdlog::info("job {}: predicted {} steps with the {} (LB {})", j.id, j.predicted_steps, controller, j.lb_steps);
  else
    spdlog::info("job {}: started without a prediction with the {} (LB {})", j.id, controller, j.lb_steps);
  emit({{"event", "job.plan"}, {"job", j.id}, {"predicted_steps", j.predicted_steps}, {"controller", controller}});
}

std::error_code JobJournal::record_plate_start(const ActiveJob& j, int plate, int welder) {
  const std::string& wname = names_.at(static_cast<std::size_t>(welder));
  if (auto ec = record_.start_plate(j.id, plate, names_[sim::kGripper], wname, j.step)) return ec;
  (void)record_.add_event(j.id, "plate.start", plate, json{{"welder", wname}, {"step", j.step}}.dump());
  return {};
}

void JobJournal::announce_plate_start(const ActiveJob& j, int plate, int welder) {
  emit({{"event", "plate.start"}, {"job", j.id}, {"plate", plate}, {"welder", names_.at(static_cast<std::size_t>(welder))}});
}

std::error_code JobJournal::record_plate_done(const ActiveJob& j, int plate, int welder) {
  const std::string& wname = names_.at(static_cast<std::size_t>(welder));
  return record_.finish_plate_with_event(j.id, plate, j.step, json{{"welder", wname}, {"step", j.step}}.dump());
}

void JobJournal::announce_plate_done(const ActiveJob& j, int plate, int welder) {
  const std::string& wname = names_.at(static_cast<std::size_t>(welder));
  spdlog::info("job {}: plate {} done by G and {} at step {} ({}/{})", j.id, plate, wname, j.step, j.plates_done,
               j.job.size());
  emit({{"event", "plate.done"}, {"job", j.id}, {"plate", plate}, {"welder", wname}, {"step", j.step},
        {"plates_done", j.plates_done}, {"plates_total", j.job.size()}});
}

json JobJournal::record_job_end(const ActiveJob& j, bool success, const std::string& controller) {
  const std::string status = success ? "done" : "failed";
  if (auto ec = record_.finish_job(j.id, status, j.step))
    spdlog::error("job {}: cannot record its end: {}", j.id, ec.message());
  // A job started without a prediction (the worker did not answer in time) has no error to show.
  const bool predicted = j.predicted_steps > 0;
  const double dev = predicted ? 100.0 * (static_cast<double>(j.step) - j.predicted_steps) / j.predicted_steps : 0.0;
  // The record's makespan counts downtime and restarts too; report the same figure.
  int makespan = j.step;
  json truth = json::object();
  if (auto row = record_.job(j.id)) {
    makespan = row->makespan_steps > 0 ? row->makespan_steps : j.step;
    truth = {{"active_steps", row->active_steps ? json(*row->active_steps) : json(nullptr)},
             {"downtime_steps", row->downtime_steps ? json(*row->downtime_steps) : json(nullptr)},
             {"restarts", row->restarts}};
  }
  json last = {{"id", j.id},
               {"status", status},
               {"makespan_steps", makespan},
               {"makespan_s", makespan * dt_},
               {"lb_steps", j.lb_steps},
               {"predicted_steps", j.predicted_steps},
               {"predicted_error_pct", predicted ? json(dev) : json(nullptr)},
               {"plates", j.job.size()},
               {"controller", controller}};
  last.update(truth);
  (void)record_.add_event(j.id, "job." + status, -1, last.dump());
  spdlog::info("job {} {}: makespan {} steps (LB {}, {})", j.id, status, j.step, j.lb_steps,
               predicted ? fmt::format("predicted {}, {:+.2f}%", j.predicted_steps, dev) : std::string("no prediction"));
  return last;
}

void JobJournal::announce_job_end(const json& last_job) {
  json ev = last_job;
  ev["event"] = "job." + last_job.value("status", std::string("failed"));
  emit(std::move(ev));
}

void JobJournal::fallback(std::int64_t job, int step, const std::string& from, const std::string& to,
                          const std::string& reason) {
  spdlog::warn("job {}: {}; the planner takes over from {} at step {}", job, reason, from, step);
  (void)record_.add_event(job, "controller.fallback", -1,
                          json{{"from", from}, {"reason", reason}, {"step", step}}.dump());
  emit({{"event", "controller.fallback"}, {"job", job}, {"from", from}, {"to", to}, {"reason", reason}, {"step", step}});
}

void JobJournal::paused(const ActiveJob& j, const std::string& why) {
  checkpoint(j, true);
  // Persisted before it is acknowledged: a restart comes up paused too.
  if (auto ec = record_.set_job_paused(j.id, true, why))
    spdlog::error("job {}: cannot record the stop ({}): {}", j.id, why, ec.message());
  if (why != "pause") return;
  (void)record_.add_event(j.id, "job.pause", -1, "");
  emit({{"event", "job.pause"}, {"job", j.id}});
}

std::error_code JobJournal::record_resume(const ActiveJob& j) { return record_.set_job_paused(j.id, false); }

void JobJournal::resumed(const ActiveJob& j) {
  (void)record_.add_event(j.id, "job.resume", -1, "");
  emit({{"event", "job.resume"}, {"job", j.id}});
}

json JobJournal::record_fault(std::int64_t job, const std::string& code, const std::string& message) {
  std::int64_t id = 0;
  // The fault row and the job's stop in one transaction, before anything is acknowledged.
  if (auto ec = record_.record_stop(job, code, message, id)) spdlog::error("cannot record the fault: {}", ec.message());
  spdlog::error("FAULT {}: {}: all motion stopped", code, message);
  return {{"id", id}, {"code", code}, {"message", message}};
}

void JobJournal::announce_fault(std::int64_t job, const std::string& code, const std::string& message) {
  emit({{"event", "fault"}, {"code", code}, {"message", message}, {"job", job}});
}

void JobJournal::fault_reset(std::int64_t job, const json& fault) {
  if (auto ec = record_.clear_faults()) spdlog::error("cannot record the reset: {}", ec.message());
  (void)record_.add_event(job, "fault.reset", -1, fault.dump());
  emit({{"event", "fault.reset"}});
}

void JobJournal::checkpoint(const ActiveJob& j, bool at_stop) {
  if (auto ec = record_.record_job_progress(j.id, j.step))
    spdlog::warn("job {}: cannot checkpoint its progress{}: {}", j.id, at_stop ? " at the stop" : "", ec.message());
}

}  // namespace hbeam::daemon
