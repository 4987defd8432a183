#pragma once
/// @file The production record: SQLite in WAL mode with jobs, plates, faults and events. Every write
/// is its own transaction, committed before the call returns, so a plate reported done is on disk.
/// The file and its -wal/-shm are 0600; a record that fails `PRAGMA quick_check` is refused at open.
/// A job's makespan is cell time from its start to its end, restarts and stops included (see
/// finish_job and docs/reliability.md).

#include <cstdint>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <stdexcept>
#include <string>
#include <system_error>
#include <vector>

#include "hbeam/sim/job.hpp"

struct sqlite3;
struct sqlite3_stmt;

namespace hbeam::daemon {

/// The record cannot be opened or its schema created (at start only).
class RecordError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// Category of SQLite result codes ("hbeam.sqlite").
[[nodiscard]] const std::error_category& sqlite_category() noexcept;

/// A plate's progress as stored: "pending", "in_progress" or "done".
struct PlateRow {
  int index = 0;             ///< plate index in the job
  sim::Plate plate;          ///< side and y
  std::string status;        ///< pending / in_progress / done
  double started_at = 0.0;   ///< unix seconds of the last start (0 if never)
  double done_at = 0.0;      ///< unix seconds of completion (0 if not done)
  int started_step = -1;     ///< job step of the last start
  int done_step = -1;        ///< job step of completion
  std::string gripper;       ///< station that riveted it
  std::string welder;        ///< station that welded it
};

/// A job as stored.
struct JobRow {
  std::int64_t id = 0;              ///< job id
  std::string status;               ///< running / done / failed
  double created_at = 0.0;          ///< unix seconds
  double finished_at = 0.0;         ///< unix seconds (0 while unfinished)
  std::optional<std::uint64_t> seed;  ///< seed of a generated job
  int lb_steps = 0;                 ///< the job's lower bound
  int predicted_steps = 0;          ///< lookahead's predicted makespan at start (0 if none)
  int makespan_steps = 0;           ///< cell time from start to end, active + downtime (0 while unfinished)
  std::string controller;           ///< controller that ran it
  std::vector<PlateRow> plates;     ///< plates in job order
  // The truthful figures (schema 1). Unknown (nullopt) on jobs finished by an older hbeamd; on an
  // unfinished job they are the tallies of its earlier runs.
  std::optional<int> active_steps;    ///< control steps run, over every run of the job
  std::optional<int> downtime_steps;  ///< downtime_s in steps of dt
  std::optional<double> downtime_s;   ///< cell seconds not driven: daemon down, paused, stopped by a fault
  std::optional<int> elapsed_steps;   ///< wall clock from start to end times the time scale, in steps
  int restarts = 0;                   ///< daemon restarts during the job
  int last_step = 0;                  ///< last step checkpointed (record_job_progress)
  bool paused = false;                ///< stopped: needs a resume (set_job_paused, record_stop, note_restart)
  std::string stop_reason;            ///< why it is stopped (empty when not)

  /// The job's plates as a sim::Job.
  [[nodiscard]] sim::Job job() const;
  /// As a JSON object for history replies.
  [[nodiscard]] nlohmann::json to_json() const;
};

/// A latched stop as stored: a fault row not yet cleared by a reset.
struct FaultRow {
  std::int64_t id = 0;      ///< fault id
  std::int64_t job = 0;     ///< job it stopped (0 when none)
  double at = 0.0;          ///< unix seconds
  std::string code;         ///< estop, alert, station_fault, link_down, watchdog, shutdown, ...
  std::string message;      ///< the reason

  /// As JSON: id, job, at, code, message.
  [[nodiscard]] nlohmann::json to_json() const;
};

/// The record's schema version (`PRAGMA user_version`); older records are migrated at open.
inline constexpr int kRecordSchemaVersion = 1;

/// The production record. Single-threaded: use it from the daemon's I/O thread.
class ProductionRecord {
 public:
  /// Opens (creating 0600, never through a symlink) the database at path, checks it with `PRAGMA
  /// quick_check`, migrates its schema, WAL mode. full_sync makes every commit durable against a power
  /// cut: a WalSyncer fdatasyncs the log off this thread, and durable_seq() says how far (an in-memory
  /// record is synchronous=FULL). Throws RecordError naming the file (a damaged record is left as it was).
  ProductionRecord(const std::string& path, bool full_sync);
  /// Syncs what was committed, checkpoints and closes.
  ~ProductionRecord();

  /// Called on the syncer's thread after each sync (see WalSyncer::Durable); full_sync on a file only.
  using Durable = std::function<void(std::uint64_t seq, std::error_code ec)>;
  /// Commits so far (each transaction counts one).
  [[nodiscard]] std::uint64_t commit_seq() const noexcept { return commits_; }
  /// Commits durable against a power cut: commit_seq() without full_sync, else the syncer's progress.
  [[nodiscard]] std::uint64_t durable_seq() const noexcept;
  /// Sets who hears that commits became durable; safe from any thread.
  void set_on_durable(Durable on_durable);
  ProductionRecord(const ProductionRecord&) = delete;
  ProductionRecord& operator=(const ProductionRecord&) = delete;

  /// Stores a new running job with all plates pending; id receives its id.
  [[nodiscard]] std::error_code create_job(const sim::Job& job, std::optional<std::uint64_t> seed, int lb_steps,
                                           int predicted_steps, const std::string& controller,
                                           std::int64_t& id);
  /// Marks a plate in progress with its robots (a done plate is left alone: kAlreadyDone).
  [[nodiscard]] std::error_code start_plate(std::int64_t job, int index, const std::string& gripper,
                                            const std::string& welder, int step);
  /// Marks a plate done; committed when this returns {}.
  [[nodiscard]] std::error_code finish_plate(std::int64_t job, int index, int step);
  /// finish_plate and its "plate.done" event (detail as JSON text) in one transaction: a crash
  /// leaves both or neither.
  [[nodiscard]] std::error_code finish_plate_with_event(std::int64_t job, int index, int step,
                                                        const std::string& detail);
  /// Puts an in-progress plate back to pending (its programs were lost).
  [[nodiscard]] std::error_code revert_plate(std::int64_t job, int index);
  /// Sets a job's predicted makespan (the start prediction arrives after the job is created).
  [[nodiscard]] std::error_code set_predicted_steps(std::int64_t job, int predicted_steps);
  /// Closes a job with status "done" or "failed". step is the Cell's step count at the end; the record
  /// stores active_steps (steps run over every run), downtime (stops and daemon restarts, from the
  /// wall clock), makespan_steps = active_steps + downtime_steps and elapsed_steps.
  [[nodiscard]] std::error_code finish_job(std::int64_t job, const std::string& status, int step);
  /// Appends an event (job 0 when none); detail is free text (JSON).
  [[nodiscard]] std::error_code add_event(std::int64_t job, const std::string& kind, int plate,
                                          const std::string& detail);
  /// Appends a latched fault; id receives its id.
  [[nodiscard]] std::error_code add_fault(std::int64_t job, const std::string& code, const std::string& message,
                                          std::int64_t& id);
  /// Marks every open fault cleared.
  [[nodiscard]] std::error_code clear_faults();

  /// dt (cell seconds a step) and time scale (cell seconds per wall second) of this daemon run, used
  /// to turn wall time into cell time; set before create_job. Defaults: 0.1 and 1.
  void set_cell_clock(double dt, double time_scale) noexcept;
  /// Cheap checkpoint of a running job: the last step reached, at this wall time (so a restart knows
  /// how far the job got). One UPDATE.
  [[nodiscard]] std::error_code record_job_progress(std::int64_t job, int step);
  /// The daemon restarted with this unfinished job: closes its previous run (steps up to the last
  /// checkpoint or plate done are active, the time since is downtime), counts the restart, marks the
  /// job stopped ("restart") and starts a new run at resume_step (the Cell's step count from now on).
  [[nodiscard]] std::error_code note_restart(std::int64_t job, int resume_step);
  /// Persists a job stopped (true: pause; downtime starts) or resumed (false: downtime ends). A job
  /// already in that state is left alone. reason is kept while stopped.
  [[nodiscard]] std::error_code set_job_paused(std::int64_t job, bool paused, const std::string& reason = "pause");
  /// A stop that needs a reset: a fault row (latched_stop() returns it until clear_faults) and the
  /// job stopped, in one transaction; job 0 when none. id receives the fault's id.
  [[nodiscard]] std::error_code record_stop(std::int64_t job, const std::string& code, const std::string& message,
                                            std::int64_t& id);
  /// The oldest fault not cleared, if any: the stop a restarted cell must come up in.
  [[nodiscard]] std::optional<FaultRow> latched_stop();

  /// The newest job still running, if any.
  [[nodiscard]] std::optional<JobRow> unfinished_job();
  /// One job by id.
  [[nodiscard]] std::optional<JobRow> job(std::int64_t id);
  /// The newest jobs, newest first.
  [[nodiscard]] std::vector<JobRow> history(int limit);
  /// Commits outstanding WAL pages into the main file.
  void checkpoint() noexcept;

 private:
  [[nodiscard]] std::error_code exec(const std::string& sql);
  [[nodiscard]] std::vector<PlateRow> plates_of(std::int64_t job);
  [[nodiscard]] std::error_code insert_fault(std::int64_t job, const std::string& code, const std::string& message,
                                             std::int64_t& id);
  [[nodiscard]] std::error_code pause_job(std::int64_t job, const std::string& reason, double now);
  void open_checked(const std::string& path);
  void migrate(const std::string& path);
  static int on_commit(void* self, sqlite3* db, const char* name, int wal_pages);
  sqlite3* db_ = nullptr;
  std::uint64_t commits_ = 0;
  std::unique_ptr<class WalSyncer> syncer_;  // full_sync on a file: durability off this thread
  double dt_ = 0.1;          // cell seconds per step
  double time_scale_ = 1.0;  // cell seconds per wall second
};

/// The plate at a statement's current row of `SELECT * FROM plates` (columns by name).
[[nodiscard]] PlateRow plate_row_from(sqlite3_stmt* row);
/// The job at a statement's current row of `SELECT * FROM jobs`, columns by name so that every schema
/// version reads alike (plates left empty); dt turns an unfinished job's downtime into steps. For
/// readers with a connection of their own (RecordReader) as for the record itself.
[[nodiscard]] JobRow job_row_from(sqlite3_stmt* row, double dt = 0.1);

/// True for a record kept in memory (an empty path or ":memory:"): no file, nothing beside it.
[[nodiscard]] bool is_memory_record(const std::string& path) noexcept;

/// Unix time now, seconds.
[[nodiscard]] double unix_now() noexcept;

}  // namespace hbeam::daemon
