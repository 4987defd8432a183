#pragma once
/// @file What the cell tells of its jobs, in one order for every event: the production record first
/// (a plate is committed done, a stop persisted, before anything reports it), then the log, then the
/// event sink (the twin, the web page, MQTT). An event waits until the record's commits before it
/// are durable (ProductionRecord::durable_seq: with full_sync, a sync off the loop's thread). The
/// Cell decides; the journal writes.

#include <array>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <system_error>
#include <utility>

#include "hbeam/daemon/active_job.hpp"
#include "hbeam/daemon/production_record.hpp"
#include "hbeam/sim/cell_state.hpp"

namespace hbeam::daemon {

/// The cell's journal. Use it only from the cell's thread.
class JobJournal {
 public:
  /// Receives events (plate done, fault, job done...) as JSON objects with their unix time "t".
  using EventSink = std::function<void(const nlohmann::json&)>;

  /// Writes into record; names the robots by station_names (G, W1..W4); dt is the cell's step, s.
  JobJournal(ProductionRecord& record, const std::array<std::string, sim::kAgentCount>& station_names, double dt);

  /// Sets the event sink.
  void set_sink(EventSink sink) { sink_ = std::move(sink); }
  /// Sends an event to the sink with its time, once what was committed before it is durable (at once
  /// when it is); nothing recorded (links, watchdogs).
  void emit(nlohmann::json event);
  /// The record's commits up to seq are durable: the events waiting for them go out, in order.
  void on_durable(std::uint64_t seq);
  /// Events waiting for the disk.
  [[nodiscard]] std::size_t waiting() const noexcept { return pending_.size(); }

  /// A new job's row (its id is set in j); an error: nothing was started.
  [[nodiscard]] std::error_code create_job(ActiveJob& j, const std::string& controller);
  /// The new job's start event, once the cell runs it.
  void job_started(const ActiveJob& j, const std::string& controller);
  /// The record's unfinished job found after a restart: the restart noted; the job waits, paused.
  void job_restarted(const ActiveJob& j);
  /// The plan began with its start prediction (j.predicted_steps, 0: none), recorded and told.
  void plan_begun(const ActiveJob& j, const std::string& controller);
  /// Plate started by G and welder, recorded; an error is the record's (the cell must stop).
  [[nodiscard]] std::error_code record_plate_start(const ActiveJob& j, int plate, int welder);
  /// The plate's start told, once the job shows it.
  void announce_plate_start(const ActiveJob& j, int plate, int welder);
  /// Plate done, committed before anything reports it; an error is the record's (the cell must stop).
  [[nodiscard]] std::error_code record_plate_done(const ActiveJob& j, int plate, int welder);
  /// The plate's end told, once the job counts it.
  void announce_plate_done(const ActiveJob& j, int plate, int welder);
  /// The job's end recorded and logged; returns the figures status shows as last_job.
  [[nodiscard]] nlohmann::json record_job_end(const ActiveJob& j, bool success, const std::string& controller);
  /// The job's end told (last_job as returned above), once the cell is idle.
  void announce_job_end(const nlohmann::json& last_job);
  /// The controller fell back (job 0: between jobs).
  void fallback(std::int64_t job, int step, const std::string& from, const std::string& to, const std::string& reason);
  /// A stop of the job that needs a resume (why: "pause" or "shutdown"), persisted before it is
  /// acknowledged; a pause is told, a shutdown not.
  void paused(const ActiveJob& j, const std::string& why);
  /// The pause cleared in the record; an error: the job stays paused.
  [[nodiscard]] std::error_code record_resume(const ActiveJob& j);
  /// The resume told, once the cell runs again.
  void resumed(const ActiveJob& j);
  /// A latched fault: the stop and the job's stop in one transaction, and logged; returns the fault
  /// as status shows it ({"id", "code", "message"}).
  [[nodiscard]] nlohmann::json record_fault(std::int64_t job, const std::string& code, const std::string& message);
  /// The fault told, once the cell shows it.
  void announce_fault(std::int64_t job, const std::string& code, const std::string& message);
  /// The latched stop cleared by a reset, recorded and told.
  void fault_reset(std::int64_t job, const nlohmann::json& fault);
  /// The job's cell time checkpointed; at a stop the record counts the downtime from it.
  void checkpoint(const ActiveJob& j, bool at_stop);

 private:
  ProductionRecord& record_;
  std::array<std::string, sim::kAgentCount> names_;
  double dt_;
  EventSink sink_;
  std::deque<std::pair<std::uint64_t, nlohmann::json>> pending_;  // (commits before it, event)
};

}  // namespace hbeam::daemon
