#include "hbeam/daemon/production_record.hpp"

#include "hbeam/daemon/wal_syncer.hpp"

#include <fcntl.h>
#include <sqlite3.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <utility>

namespace hbeam::daemon {
namespace {

class SqliteCategory final : public std::error_category {
 public:
  const char* name() const noexcept override { return "hbeam.sqlite"; }
  std::string message(int ev) const override { return sqlite3_errstr(ev); }
};

/// A prepared statement, finalised on scope exit.
class Statement {
 public:
  Statement(sqlite3* db, const char* sql) { rc_ = sqlite3_prepare_v2(db, sql, -1, &stmt_, nullptr); }
  ~Statement() { sqlite3_finalize(stmt_); }
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;
  [[nodiscard]] bool ok() const noexcept { return rc_ == SQLITE_OK; }
  [[nodiscard]] int rc() const noexcept { return rc_; }
  Statement& bind(int i, std::int64_t v) {
    if (rc_ == SQLITE_OK) rc_ = sqlite3_bind_int64(stmt_, i, v);
    return *this;
  }
  Statement& bind(int i, double v) {
    if (rc_ == SQLITE_OK) rc_ = sqlite3_bind_double(stmt_, i, v);
    return *this;
  }
  Statement& bind(int i, const std::string& v) {
    if (rc_ == SQLITE_OK) rc_ = sqlite3_bind_text(stmt_, i, v.c_str(), static_cast<int>(v.size()), SQLITE_TRANSIENT);
    return *this;
  }
  Statement& bind_null(int i) {
    if (rc_ == SQLITE_OK) rc_ = sqlite3_bind_null(stmt_, i);
    return *this;
  }
  /// SQLITE_ROW, SQLITE_DONE or an error.
  int step() {
    if (rc_ != SQLITE_OK && rc_ != SQLITE_ROW && rc_ != SQLITE_DONE) return rc_;
    rc_ = sqlite3_step(stmt_);
    return rc_;
  }
  [[nodiscard]] std::int64_t i64(int col) const { return sqlite3_column_int64(stmt_, col); }
  [[nodiscard]] double f64(int col) const { return sqlite3_column_double(stmt_, col); }
  [[nodiscard]] bool null(int col) const { return sqlite3_column_type(stmt_, col) == SQLITE_NULL; }
  [[nodiscard]] std::string text(int col) const {
    const unsigned char* t = sqlite3_column_text(stmt_, col);
    return t ? std::string(reinterpret_cast<const char*>(t)) : std::string();
  }

 private:
  sqlite3_stmt* stmt_ = nullptr;
  int rc_ = SQLITE_OK;
};

std::error_code sql_error(int rc) { return {rc, sqlite_category()}; }

std::error_code done_or_error(Statement& s) {
  const int rc = s.step();
  return rc == SQLITE_DONE ? std::error_code{} : sql_error(rc);
}

constexpr const char* kSchema = R"sql(
CREATE TABLE IF NOT EXISTS jobs (
  id INTEGER PRIMARY KEY AUTOINCREMENT,
  status TEXT NOT NULL,
  created_at REAL NOT NULL,
  finished_at REAL,
  seed INTEGER,
  lb_steps INTEGER NOT NULL,
  predicted_steps INTEGER NOT NULL DEFAULT 0,
  makespan_steps INTEGER,
  controller TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS plates (
  job_id INTEGER NOT NULL REFERENCES jobs(id),
  idx INTEGER NOT NULL,
  side INTEGER NOT NULL,
  y REAL NOT NULL,
  status TEXT NOT NULL CHECK (status IN ('pending', 'in_progress', 'done')),
  started_at REAL,
  done_at REAL,
  started_step INTEGER,
  done_step INTEGER,
  gripper TEXT,
  welder TEXT,
  PRIMARY KEY (job_id, idx)
);
CREATE TABLE IF NOT EXISTS faults (
  id INTEGER PRIMARY KEY AUTOINCREMENT,
  job_id INTEGER,
  at REAL NOT NULL,
  code TEXT NOT NULL,
  message TEXT NOT NULL,
  cleared_at REAL
);
CREATE TABLE IF NOT EXISTS events (
  id INTEGER PRIMARY KEY AUTOINCREMENT,
  job_id INTEGER,
  at REAL NOT NULL,
  kind TEXT NOT NULL,
  plate INTEGER,
  detail TEXT
);
)sql";

/// Schema 0 -> 1: the truthful job figures, progress checkpoints and the persisted stop. A job left
/// running by an older hbeamd starts its tallies at zero; finished ones keep NULL (unknown).
constexpr const char* kMigrateTo1 = R"sql(
ALTER TABLE jobs ADD COLUMN active_steps INTEGER;
ALTER TABLE jobs ADD COLUMN downtime_s REAL;
ALTER TABLE jobs ADD COLUMN downtime_steps INTEGER;
ALTER TABLE jobs ADD COLUMN elapsed_s REAL;
ALTER TABLE jobs ADD COLUMN elapsed_steps INTEGER;
ALTER TABLE jobs ADD COLUMN restarts INTEGER NOT NULL DEFAULT 0;
ALTER TABLE jobs ADD COLUMN last_step INTEGER;
ALTER TABLE jobs ADD COLUMN last_progress_at REAL;
ALTER TABLE jobs ADD COLUMN run_started_at REAL;
ALTER TABLE jobs ADD COLUMN run_start_step INTEGER;
ALTER TABLE jobs ADD COLUMN run_time_scale REAL;
ALTER TABLE jobs ADD COLUMN paused INTEGER NOT NULL DEFAULT 0;
ALTER TABLE jobs ADD COLUMN paused_at REAL;
ALTER TABLE jobs ADD COLUMN stop_reason TEXT;
UPDATE jobs SET active_steps=0, downtime_s=0, elapsed_s=0, run_started_at=created_at, run_start_step=0
  WHERE status='running';
PRAGMA user_version=1;
)sql";

/// Creates path 0600 if it is not there, never through a symlink (the -wal and -shm SQLite creates
/// later take the main file's mode). Throws RecordError.
void create_private(const std::string& path) {
  struct stat st {};
  if (::lstat(path.c_str(), &st) == 0) {
    if (S_ISLNK(st.st_mode)) throw RecordError("db: '" + path + "' is a symbolic link; refusing to follow it");
    return;
  }
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_NOFOLLOW | O_CLOEXEC, 0600);
  if (fd >= 0) {
    ::close(fd);
    return;
  }
  if (errno == EEXIST) return;  // created meanwhile: sqlite3_open_v2 refuses it if it is a symlink
  throw RecordError("db: cannot create '" + path + "': " + std::strerror(errno));
}

/// Narrows an existing regular file to owner-only access (a record made before this rule, or by hand).
void make_private(const std::string& path) {
  struct stat st {};
  if (::lstat(path.c_str(), &st) != 0 || !S_ISREG(st.st_mode) || (st.st_mode & 077) == 0) return;
  (void)::chmod(path.c_str(), st.st_mode & 0700);
}

/// What `PRAGMA quick_check` found wrong; empty when the record is sound.
std::string quick_check(sqlite3* db) {
  std::string found;
  auto add = [&](const std::string& what) {
    if (found.size() > 400) return;
    if (!found.empty()) found += "; ";
    for (char c : what) found += (c == '\n' || c == '\r') ? ' ' : c;  // one log line
  };
  Statement s(db, "PRAGMA quick_check");
  if (!s.ok()) return sqlite3_errmsg(db);
  int rc = SQLITE_OK;
  while ((rc = s.step()) == SQLITE_ROW) {
    const std::string row = s.text(0);
    if (row != "ok") add(row);
  }
  if (rc != SQLITE_DONE) add(sqlite3_errmsg(db));
  return found;
}

/// Cell seconds in steps of dt, rounded.
int to_steps(double cell_s, double dt) { return static_cast<int>(std::llround(std::max(0.0, cell_s) / dt)); }

}  // namespace

const std::error_category& sqlite_category() noexcept {
  static const SqliteCategory category;
  return category;
}

double unix_now() noexcept {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

sim::Job JobRow::job() const {
  sim::Job j;
  for (const auto& p : plates) j.push_back(p.plate);
  return j;
}

nlohmann::json JobRow::to_json() const {
  nlohmann::json plates_json = nlohmann::json::array();
  int done = 0;
  for (const auto& p : plates) {
    if (p.status == "done") ++done;
    plates_json.push_back({{"index", p.index},
                           {"side", p.plate.side},
                           {"y", p.plate.y},
                           {"status", p.status},
                           {"done_step", p.done_step},
                           {"gripper", p.gripper},
                           {"welder", p.welder}});
  }
  nlohmann::json j = {{"id", id},
                      {"status", status},
                      {"created_at", created_at},
                      {"finished_at", finished_at},
                      {"lb_steps", lb_steps},
                      {"predicted_steps", predicted_steps},
                      {"makespan_steps", makespan_steps},
                      {"controller", controller},
                      {"plates_total", plates.size()},
                      {"plates_done", done},
                      {"plates", plates_json}};
  j["seed"] = seed ? nlohmann::json(*seed) : nlohmann::json(nullptr);
  auto or_null = [](const auto& v) { return v ? nlohmann::json(*v) : nlohmann::json(nullptr); };
  j["active_steps"] = or_null(active_steps);
  j["downtime_steps"] = or_null(downtime_steps);
  j["downtime_s"] = or_null(downtime_s);
  j["elapsed_steps"] = or_null(elapsed_steps);
  j["restarts"] = restarts;
  j["last_step"] = last_step;
  j["paused"] = paused;
  j["stop_reason"] = stop_reason;
  return j;
}

bool is_memory_record(const std::string& path) noexcept { return path.empty() || path == ":memory:"; }

nlohmann::json FaultRow::to_json() const {
  return {{"id", id}, {"job", job}, {"at", at}, {"code", code}, {"message", message}};
}

ProductionRecord::ProductionRecord(const std::string& path, bool full_sync) {
  open_checked(path);
  // With the syncer, commits are NORMAL (no fsync on the caller's thread) and the syncer makes them durable.
  const bool syncer = full_sync && !is_memory_record(path);
  const std::string setup = std::string("PRAGMA journal_mode=WAL; PRAGMA foreign_keys=ON; PRAGMA synchronous=") +
                            (full_sync && !syncer ? "FULL;" : "NORMAL;") + kSchema;
  char* err = nullptr;
  if (sqlite3_exec(db_, setup.c_str(), nullptr, nullptr, &err) != SQLITE_OK) {
    const std::string msg = err ? err : "unknown error";
    sqlite3_free(err);
    sqlite3_close(db_);
    db_ = nullptr;
    throw RecordError("db: cannot set up '" + path + "': " + msg);
  }
  migrate(path);
  if (!is_memory_record(path)) {
    // A record from before the 0600 rule, and WAL files SQLite made from its mode.
    for (const char* suffix : {"", "-wal", "-shm"}) make_private(path + suffix);
  }
  if (syncer) syncer_ = std::make_unique<WalSyncer>(path + "-wal");
  sqlite3_wal_hook(db_, &ProductionRecord::on_commit, this);
}

int ProductionRecord::on_commit(void* self, sqlite3* db, const char*, int wal_pages) {
  auto* r = static_cast<ProductionRecord*>(self);
  ++r->commits_;
  // The hook replaces SQLite's automatic checkpoint: the same rule, at 1000 pages. Before a checkpoint
  // copies the log into the database, SQLite syncs the log itself (NORMAL does).
  if (wal_pages >= 1000) sqlite3_wal_checkpoint_v2(db, nullptr, SQLITE_CHECKPOINT_PASSIVE, nullptr, nullptr);
  if (r->syncer_) r->syncer_->request(r->commits_);
  return SQLITE_OK;
}

std::uint64_t ProductionRecord::durable_seq() const noexcept { return syncer_ ? syncer_->synced() : commits_; }

void ProductionRecord::set_on_durable(Durable on_durable) {
  if (syncer_) syncer_->set_on_durable(std::move(on_durable));
}

void ProductionRecord::open_checked(const std::string& path) {
  if (!is_memory_record(path)) create_private(path);
  if (sqlite3_open_v2(path.c_str(), &db_,
                      SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_FULLMUTEX | SQLITE_OPEN_NOFOLLOW,
                      nullptr) != SQLITE_OK) {
    const std::string msg = db_ ? sqlite3_errmsg(db_) : "out of memory";
    sqlite3_close(db_);
    db_ = nullptr;
    throw RecordError("db: cannot open '" + path + "': " + msg);
  }
  // Until the check passes nothing may be written, not even the checkpoint of closing.
  sqlite3_db_config(db_, SQLITE_DBCONFIG_NO_CKPT_ON_CLOSE, 1, nullptr);
  sqlite3_busy_timeout(db_, 2000);
  const std::string damage = quick_check(db_);
  if (!damage.empty()) {
    sqlite3_close(db_);
    db_ = nullptr;
    throw RecordError("db: '" + path + "' is damaged, PRAGMA quick_check says: " + damage +
                      " (left untouched: restore it from a backup or move it aside)");
  }
  int version = 0;
  {
    Statement s(db_, "PRAGMA user_version");
    if (s.step() == SQLITE_ROW) version = static_cast<int>(s.i64(0));
  }
  if (version > kRecordSchemaVersion) {
    sqlite3_close(db_);
    db_ = nullptr;
    throw RecordError("db: '" + path + "' has schema version " + std::to_string(version) +
                      ", newer than this hbeamd's " + std::to_string(kRecordSchemaVersion) + " (left untouched)");
  }
  sqlite3_db_config(db_, SQLITE_DBCONFIG_NO_CKPT_ON_CLOSE, 0, nullptr);
}

void ProductionRecord::migrate(const std::string& path) {
  auto fail = [&](const std::string& what) {
    (void)exec("ROLLBACK");
    sqlite3_close(db_);
    db_ = nullptr;
    throw RecordError("db: '" + path + "': cannot migrate the schema: " + what);
  };
  // The version is read inside the write transaction: two daemons opening one record migrate once.
  if (exec("BEGIN IMMEDIATE")) fail(sqlite3_errmsg(db_));
  int version = 0;
  {
    Statement s(db_, "PRAGMA user_version");
    if (s.step() == SQLITE_ROW) version = static_cast<int>(s.i64(0));
  }
  if (version < 1) {
    char* err = nullptr;
    if (sqlite3_exec(db_, kMigrateTo1, nullptr, nullptr, &err) != SQLITE_OK) {
      const std::string msg = err ? err : "unknown error";
      sqlite3_free(err);
      fail("version 0 to 1: " + msg);
    }
  }
  if (exec("COMMIT")) fail(sqlite3_errmsg(db_));
}

ProductionRecord::~ProductionRecord() {
  if (syncer_) syncer_->set_on_durable(nullptr);
  syncer_.reset();  // the last commits synced first
  checkpoint();
  sqlite3_close(db_);
}

void ProductionRecord::checkpoint() noexcept {
  if (db_) sqlite3_wal_checkpoint_v2(db_, nullptr, SQLITE_CHECKPOINT_PASSIVE, nullptr, nullptr);
}

std::error_code ProductionRecord::exec(const std::string& sql) {
  const int rc = sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, nullptr);
  return rc == SQLITE_OK ? std::error_code{} : sql_error(rc);
}

std::error_code ProductionRecord::create_job(const sim::Job& job, std::optional<std::uint64_t> seed, int lb_steps,
                                             int predicted_steps, const std::string& controller,
                                             std::int64_t& id) {
  if (auto ec = exec("BEGIN IMMEDIATE")) return ec;
  auto fail = [&](std::error_code ec) {
    (void)exec("ROLLBACK");
    return ec;
  };
  {
    Statement s(db_,
                "INSERT INTO jobs (status, created_at, seed, lb_steps, predicted_steps, controller, active_steps, "
                "downtime_s, elapsed_s, restarts, last_step, last_progress_at, run_started_at, run_start_step, "
                "run_time_scale, paused) VALUES ('running', ?1, ?2, ?3, ?4, ?5, 0, 0, 0, 0, 0, ?1, ?1, 0, ?6, 0)");
    s.bind(1, unix_now());
    if (seed)
      s.bind(2, static_cast<std::int64_t>(*seed));
    else
      s.bind_null(2);
    s.bind(3, std::int64_t{lb_steps}).bind(4, std::int64_t{predicted_steps}).bind(5, controller).bind(6, time_scale_);
    if (auto ec = done_or_error(s)) return fail(ec);
  }
  id = sqlite3_last_insert_rowid(db_);
  for (std::size_t i = 0; i < job.size(); ++i) {
    Statement s(db_, "INSERT INTO plates (job_id, idx, side, y, status) VALUES (?, ?, ?, ?, 'pending')");
    s.bind(1, id).bind(2, static_cast<std::int64_t>(i)).bind(3, std::int64_t{job[i].side}).bind(4, job[i].y);
    if (auto ec = done_or_error(s)) return fail(ec);
  }
  return exec("COMMIT");
}

std::error_code ProductionRecord::start_plate(std::int64_t job, int index, const std::string& gripper,
                                              const std::string& welder, int step) {
  Statement s(db_,
              "UPDATE plates SET status='in_progress', started_at=?, started_step=?, gripper=?, welder=? "
              "WHERE job_id=? AND idx=? AND status != 'done'");
  s.bind(1, unix_now()).bind(2, std::int64_t{step}).bind(3, gripper).bind(4, welder).bind(5, job).bind(
      6, std::int64_t{index});
  if (auto ec = done_or_error(s)) return ec;
  return sqlite3_changes(db_) == 1 ? std::error_code{} : std::make_error_code(std::errc::invalid_argument);
}

std::error_code ProductionRecord::finish_plate(std::int64_t job, int index, int step) {
  Statement s(db_,
              "UPDATE plates SET status='done', done_at=?, done_step=? "
              "WHERE job_id=? AND idx=? AND status='in_progress'");
  s.bind(1, unix_now()).bind(2, std::int64_t{step}).bind(3, job).bind(4, std::int64_t{index});
  if (auto ec = done_or_error(s)) return ec;
  return sqlite3_changes(db_) == 1 ? std::error_code{} : std::make_error_code(std::errc::invalid_argument);
}

std::error_code ProductionRecord::finish_plate_with_event(std::int64_t job, int index, int step,
                                                          const std::string& detail) {
  if (auto ec = exec("BEGIN IMMEDIATE")) return ec;
  std::error_code ec = finish_plate(job, index, step);
  if (!ec) ec = add_event(job, "plate.done", index, detail);
  if (ec) {
    (void)exec("ROLLBACK");
    return ec;
  }
  return exec("COMMIT");
}

std::error_code ProductionRecord::revert_plate(std::int64_t job, int index) {
  Statement s(db_, "UPDATE plates SET status='pending' WHERE job_id=? AND idx=? AND status='in_progress'");
  s.bind(1, job).bind(2, std::int64_t{index});
  return done_or_error(s);
}

std::error_code ProductionRecord::set_predicted_steps(std::int64_t job, int predicted_steps) {
  Statement s(db_, "UPDATE jobs SET predicted_steps=? WHERE id=?");
  s.bind(1, std::int64_t{predicted_steps}).bind(2, job);
  return done_or_error(s);
}

namespace {

/// The accounting columns of a running job, NULLs (a job an older hbeamd left running) filled in.
struct RunFigures {
  double run_started_at = 0.0;
  int run_start_step = 0;
  double run_time_scale = 1.0;
  int last_step = 0;
  double last_progress_at = 0.0;
  bool paused = false;
  double paused_at = 0.0;
  int active_steps = 0;
  double downtime_s = 0.0;
  double elapsed_s = 0.0;
};

std::optional<RunFigures> running_figures(sqlite3* db, std::int64_t job, double time_scale) {
  Statement s(db,
              "SELECT COALESCE(run_started_at, created_at), COALESCE(run_start_step, 0), run_time_scale, "
              "last_step, last_progress_at, paused, paused_at, COALESCE(active_steps, 0), "
              "COALESCE(downtime_s, 0), COALESCE(elapsed_s, 0) FROM jobs WHERE id=? AND status='running'");
  s.bind(1, job);
  if (s.step() != SQLITE_ROW) return std::nullopt;
  RunFigures f;
  f.run_started_at = s.f64(0);
  f.run_start_step = static_cast<int>(s.i64(1));
  f.run_time_scale = s.null(2) ? time_scale : s.f64(2);
  f.last_step = s.null(3) ? f.run_start_step : static_cast<int>(s.i64(3));
  f.last_progress_at = s.null(4) ? f.run_started_at : s.f64(4);
  f.paused = s.i64(5) != 0;
  f.paused_at = s.null(6) ? f.run_started_at : std::max(f.run_started_at, s.f64(6));
  f.active_steps = static_cast<int>(s.i64(7));
  f.downtime_s = s.f64(8);
  f.elapsed_s = s.f64(9);
  return f;
}

}  // namespace

void ProductionRecord::set_cell_clock(double dt, double time_scale) noexcept {
  if (dt > 0.0) dt_ = dt;
  if (time_scale > 0.0) time_scale_ = time_scale;
}

std::error_code ProductionRecord::record_job_progress(std::int64_t job, int step) {
  Statement s(db_, "UPDATE jobs SET last_step=?, last_progress_at=? WHERE id=? AND status='running'");
  s.bind(1, std::int64_t{step}).bind(2, unix_now()).bind(3, job);
  if (auto ec = done_or_error(s)) return ec;
  return sqlite3_changes(db_) == 1 ? std::error_code{} : std::make_error_code(std::errc::invalid_argument);
}

std::error_code ProductionRecord::note_restart(std::int64_t job, int resume_step) {
  if (auto ec = exec("BEGIN IMMEDIATE")) return ec;
  auto fail = [&](std::error_code ec) {
    (void)exec("ROLLBACK");
    return ec;
  };
  const auto f = running_figures(db_, job, time_scale_);
  if (!f) return fail(std::make_error_code(std::errc::invalid_argument));
  const double now = unix_now();
  // How far the previous run got: its last checkpoint or its last plate done, whichever is later.
  int reached = f->last_step;
  double reached_at = f->last_progress_at;
  {
    Statement s(db_,
                "SELECT done_step, done_at FROM plates WHERE job_id=? AND status='done' AND done_at >= ? "
                "ORDER BY done_at DESC LIMIT 1");
    s.bind(1, job).bind(2, f->run_started_at);
    if (s.step() == SQLITE_ROW && s.f64(1) > reached_at) {
      reached = static_cast<int>(s.i64(0));
      reached_at = s.f64(1);
    }
  }
  if (reached_at < f->run_started_at) {
    reached = f->run_start_step;
    reached_at = f->run_started_at;
  }
  // Downtime from the stop (if it was stopped) or from the last sign of progress, until now.
  const double down_from = f->paused ? std::min(f->paused_at, reached_at) : reached_at;
  const double down_s = std::max(0.0, now - down_from) * time_scale_;
  Statement s(db_,
              "UPDATE jobs SET active_steps=?, downtime_s=?, elapsed_s=?, restarts=restarts+1, run_started_at=?, "
              "run_start_step=?, run_time_scale=?, last_step=?, last_progress_at=?, paused=1, paused_at=?, "
              "stop_reason=CASE WHEN paused=1 AND stop_reason IS NOT NULL THEN stop_reason ELSE 'restart' END "
              "WHERE id=?");
  s.bind(1, std::int64_t{f->active_steps + std::max(0, reached - f->run_start_step)})
      .bind(2, f->downtime_s + down_s)
      .bind(3, f->elapsed_s + std::max(0.0, down_from - f->run_started_at) * f->run_time_scale + down_s)
      .bind(4, now)
      .bind(5, std::int64_t{resume_step})
      .bind(6, time_scale_)
      .bind(7, std::int64_t{resume_step})
      .bind(8, now)
      .bind(9, now)
      .bind(10, job);
  if (auto ec = done_or_error(s)) return fail(ec);
  return exec("COMMIT");
}

std::error_code ProductionRecord::pause_job(std::int64_t job, const std::string& reason, double now) {
  Statement s(db_, "UPDATE jobs SET paused=1, paused_at=?, stop_reason=? WHERE id=? AND status='running' AND paused=0");
  s.bind(1, now).bind(2, reason).bind(3, job);
  return done_or_error(s);
}

std::error_code ProductionRecord::set_job_paused(std::int64_t job, bool paused, const std::string& reason) {
  if (auto ec = exec("BEGIN IMMEDIATE")) return ec;
  auto fail = [&](std::error_code ec) {
    (void)exec("ROLLBACK");
    return ec;
  };
  const auto f = running_figures(db_, job, time_scale_);
  if (!f) return fail(std::make_error_code(std::errc::invalid_argument));
  const double now = unix_now();
  if (paused) {
    if (auto ec = pause_job(job, reason, now)) return fail(ec);
  } else if (f->paused) {
    // The stop's downtime is counted here, once: the job goes on from now, so a later restart counts
    // its downtime from here at the earliest (not from progress made before this stop).
    Statement s(db_,
                "UPDATE jobs SET downtime_s=?, paused=0, paused_at=NULL, stop_reason=NULL, "
                "last_progress_at=MAX(COALESCE(last_progress_at, 0), ?) WHERE id=?");
    s.bind(1, f->downtime_s + std::max(0.0, now - f->paused_at) * time_scale_).bind(2, now).bind(3, job);
    if (auto ec = done_or_error(s)) return fail(ec);
  }
  return exec("COMMIT");
}

std::error_code ProductionRecord::record_stop(std::int64_t job, const std::string& code, const std::string& message,
                                              std::int64_t& id) {
  if (auto ec = exec("BEGIN IMMEDIATE")) return ec;
  std::error_code ec = insert_fault(job, code, message, id);
  if (!ec && job > 0) ec = pause_job(job, code, unix_now());
  if (ec) {
    (void)exec("ROLLBACK");
    return ec;
  }
  return exec("COMMIT");
}

std::optional<FaultRow> ProductionRecord::latched_stop() {
  Statement s(db_, "SELECT id, job_id, at, code, message FROM faults WHERE cleared_at IS NULL ORDER BY id LIMIT 1");
  if (s.step() != SQLITE_ROW) return std::nullopt;
  FaultRow r;
  r.id = s.i64(0);
  r.job = s.null(1) ? 0 : s.i64(1);
  r.at = s.f64(2);
  r.code = s.text(3);
  r.message = s.text(4);
  return r;
}

std::error_code ProductionRecord::finish_job(std::int64_t job, const std::string& status, int step) {
  if (auto ec = exec("BEGIN IMMEDIATE")) return ec;
  auto fail = [&](std::error_code ec) {
    (void)exec("ROLLBACK");
    return ec;
  };
  const auto f = running_figures(db_, job, time_scale_);
  if (!f) return fail(std::make_error_code(std::errc::invalid_argument));
  const double now = unix_now();
  const int active = f->active_steps + std::max(0, step - f->run_start_step);
  const double downtime_s = f->downtime_s + (f->paused ? std::max(0.0, now - f->paused_at) * time_scale_ : 0.0);
  const int downtime_steps = to_steps(downtime_s, dt_);
  const double elapsed_s = f->elapsed_s + std::max(0.0, now - f->run_started_at) * time_scale_;
  Statement s(db_,
              "UPDATE jobs SET status=?, finished_at=?, makespan_steps=?, active_steps=?, downtime_s=?, "
              "downtime_steps=?, elapsed_s=?, elapsed_steps=?, last_step=?, last_progress_at=?, paused=0, "
              "paused_at=NULL WHERE id=?");
  s.bind(1, status)
      .bind(2, now)
      .bind(3, std::int64_t{active + downtime_steps})
      .bind(4, std::int64_t{active})
      .bind(5, downtime_s)
      .bind(6, std::int64_t{downtime_steps})
      .bind(7, elapsed_s)
      .bind(8, std::int64_t{to_steps(elapsed_s, dt_)})
      .bind(9, std::int64_t{step})
      .bind(10, now)
      .bind(11, job);
  if (auto ec = done_or_error(s)) return fail(ec);
  return exec("COMMIT");
}

std::error_code ProductionRecord::add_event(std::int64_t job, const std::string& kind, int plate,
                                            const std::string& detail) {
  Statement s(db_, "INSERT INTO events (job_id, at, kind, plate, detail) VALUES (?, ?, ?, ?, ?)");
  if (job > 0)
    s.bind(1, job);
  else
    s.bind_null(1);
  s.bind(2, unix_now()).bind(3, kind);
  if (plate >= 0)
    s.bind(4, std::int64_t{plate});
  else
    s.bind_null(4);
  s.bind(5, detail);
  return done_or_error(s);
}

std::error_code ProductionRecord::add_fault(std::int64_t job, const std::string& code, const std::string& message,
                                            std::int64_t& id) {
  return insert_fault(job, code, message, id);
}

std::error_code ProductionRecord::insert_fault(std::int64_t job, const std::string& code, const std::string& message,
                                               std::int64_t& id) {
  Statement s(db_, "INSERT INTO faults (job_id, at, code, message) VALUES (?, ?, ?, ?)");
  if (job > 0)
    s.bind(1, job);
  else
    s.bind_null(1);
  s.bind(2, unix_now()).bind(3, code).bind(4, message);
  if (auto ec = done_or_error(s)) return ec;
  id = sqlite3_last_insert_rowid(db_);
  return {};
}

std::error_code ProductionRecord::clear_faults() {
  Statement s(db_, "UPDATE faults SET cleared_at=? WHERE cleared_at IS NULL");
  s.bind(1, unix_now());
  return done_or_error(s);
}

namespace {

int int_of(sqlite3_stmt* st, int c) { return static_cast<int>(sqlite3_column_int64(st, c)); }
bool is_null(sqlite3_stmt* st, int c) { return sqlite3_column_type(st, c) == SQLITE_NULL; }
std::string text_of(sqlite3_stmt* st, int c) {
  const unsigned char* t = sqlite3_column_text(st, c);
  return t ? std::string(reinterpret_cast<const char*>(t)) : std::string();
}

}  // namespace

PlateRow plate_row_from(sqlite3_stmt* st) {
  PlateRow r;
  for (int c = 0; c < sqlite3_column_count(st); ++c) {
    const std::string_view n = sqlite3_column_name(st, c);
    if (n == "idx") r.index = int_of(st, c);
    else if (n == "side") r.plate.side = int_of(st, c);
    else if (n == "y") r.plate.y = sqlite3_column_double(st, c);
    else if (n == "status") r.status = text_of(st, c);
    else if (n == "started_at") r.started_at = sqlite3_column_double(st, c);
    else if (n == "done_at") r.done_at = sqlite3_column_double(st, c);
    else if (n == "started_step") r.started_step = is_null(st, c) ? -1 : int_of(st, c);
    else if (n == "done_step") r.done_step = is_null(st, c) ? -1 : int_of(st, c);
    else if (n == "gripper") r.gripper = text_of(st, c);
    else if (n == "welder") r.welder = text_of(st, c);
  }
  return r;
}

JobRow job_row_from(sqlite3_stmt* st, double dt) {
  JobRow r;
  for (int c = 0; c < sqlite3_column_count(st); ++c) {
    const std::string_view n = sqlite3_column_name(st, c);
    const bool null = is_null(st, c);
    if (n == "id") r.id = sqlite3_column_int64(st, c);
    else if (n == "status") r.status = text_of(st, c);
    else if (n == "created_at") r.created_at = sqlite3_column_double(st, c);
    else if (n == "finished_at") r.finished_at = sqlite3_column_double(st, c);
    else if (n == "seed") { if (!null) r.seed = static_cast<std::uint64_t>(sqlite3_column_int64(st, c)); }
    else if (n == "lb_steps") r.lb_steps = int_of(st, c);
    else if (n == "predicted_steps") r.predicted_steps = int_of(st, c);
    else if (n == "makespan_steps") r.makespan_steps = int_of(st, c);
    else if (n == "controller") r.controller = text_of(st, c);
    else if (n == "active_steps") { if (!null) r.active_steps = int_of(st, c); }
    else if (n == "downtime_s") { if (!null) r.downtime_s = sqlite3_column_double(st, c); }
    else if (n == "downtime_steps") { if (!null) r.downtime_steps = int_of(st, c); }
    else if (n == "elapsed_steps") { if (!null) r.elapsed_steps = int_of(st, c); }
    else if (n == "restarts") r.restarts = int_of(st, c);
    else if (n == "last_step") r.last_step = int_of(st, c);
    else if (n == "paused") r.paused = int_of(st, c) != 0;
    else if (n == "stop_reason") r.stop_reason = text_of(st, c);
  }
  // Unfinished: downtime_steps is stored at the end; until then it is the tally so far.
  if (!r.downtime_steps && r.downtime_s && dt > 0.0) r.downtime_steps = to_steps(*r.downtime_s, dt);
  return r;
}

std::vector<PlateRow> ProductionRecord::plates_of(std::int64_t job) {
  std::vector<PlateRow> rows;
  sqlite3_stmt* st = nullptr;
  if (sqlite3_prepare_v2(db_, "SELECT * FROM plates WHERE job_id=? ORDER BY idx", -1, &st, nullptr) == SQLITE_OK &&
      sqlite3_bind_int64(st, 1, job) == SQLITE_OK) {
    while (sqlite3_step(st) == SQLITE_ROW) rows.push_back(plate_row_from(st));
  }
  sqlite3_finalize(st);
  return rows;
}

std::optional<JobRow> ProductionRecord::unfinished_job() {
  std::optional<std::int64_t> id;
  {
    Statement s(db_, "SELECT id FROM jobs WHERE status='running' ORDER BY id DESC LIMIT 1");
    if (s.step() == SQLITE_ROW) id = s.i64(0);
  }
  if (!id) return std::nullopt;
  return job(*id);
}

std::optional<JobRow> ProductionRecord::job(std::int64_t id) {
  std::optional<JobRow> r;
  sqlite3_stmt* st = nullptr;
  if (sqlite3_prepare_v2(db_, "SELECT * FROM jobs WHERE id=?", -1, &st, nullptr) == SQLITE_OK &&
      sqlite3_bind_int64(st, 1, id) == SQLITE_OK && sqlite3_step(st) == SQLITE_ROW)
    r = job_row_from(st, dt_);
  sqlite3_finalize(st);
  if (r) r->plates = plates_of(id);
  return r;
}

std::vector<JobRow> ProductionRecord::history(int limit) {
  std::vector<std::int64_t> ids;
  {
    Statement s(db_, "SELECT id FROM jobs ORDER BY id DESC LIMIT ?");
    s.bind(1, std::int64_t{limit});
    while (s.step() == SQLITE_ROW) ids.push_back(s.i64(0));
  }
  std::vector<JobRow> rows;
  for (const auto id : ids)
    if (auto r = job(id)) rows.push_back(std::move(*r));
  return rows;
}

}  // namespace hbeam::daemon
