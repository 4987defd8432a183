#pragma once
/// @file The production record: SQLite in WAL mode with jobs, plates, faults and events. Every write
/// is its own transaction, committed before the call returns, so a plate reported done is on disk.

#include <cstdint>
#include <nlohmann/json.hpp>
#include <optional>
#include <stdexcept>
#include <string>
#include <system_error>
#include <vector>

#include "hbeam/sim/job.hpp"

struct sqlite3;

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
  int makespan_steps = 0;           ///< measured makespan (0 while unfinished)
  std::string controller;           ///< controller that ran it
  std::vector<PlateRow> plates;     ///< plates in job order

  /// The job's plates as a sim::Job.
  [[nodiscard]] sim::Job job() const;
  /// As a JSON object for history replies.
  [[nodiscard]] nlohmann::json to_json() const;
};

/// The production record. Single-threaded: use it from the daemon's I/O thread.
class ProductionRecord {
 public:
  /// Opens (creating) the database at path, WAL mode; full_sync sets synchronous=FULL. Throws RecordError.
  ProductionRecord(const std::string& path, bool full_sync);
  /// Checkpoints and closes.
  ~ProductionRecord();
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
  /// Closes a job with status "done" or "failed" and its makespan.
  [[nodiscard]] std::error_code finish_job(std::int64_t job, const std::string& status, int makespan_steps);
  /// Appends an event (job 0 when none); detail is free text (JSON).
  [[nodiscard]] std::error_code add_event(std::int64_t job, const std::string& kind, int plate,
                                          const std::string& detail);
  /// Appends a latched fault; id receives its id.
  [[nodiscard]] std::error_code add_fault(std::int64_t job, const std::string& code, const std::string& message,
                                          std::int64_t& id);
  /// Marks every open fault cleared.
  [[nodiscard]] std::error_code clear_faults();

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
  sqlite3* db_ = nullptr;
};

/// Unix time now, seconds.
[[nodiscard]] double unix_now() noexcept;

}  // namespace hbeam::daemon
