#include "hbeam/daemon/production_record.hpp"

#include <sqlite3.h>

#include <chrono>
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
  return j;
}

ProductionRecord::ProductionRecord(const std::string& path, bool full_sync) {
  if (sqlite3_open_v2(path.c_str(), &db_, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_FULLMUTEX,
                      nullptr) != SQLITE_OK) {
    const std::string msg = db_ ? sqlite3_errmsg(db_) : "out of memory";
    sqlite3_close(db_);
    db_ = nullptr;
    throw RecordError("db: cannot open '" + path + "': " + msg);
  }
  sqlite3_busy_timeout(db_, 2000);
  const std::string setup = std::string("PRAGMA journal_mode=WAL; PRAGMA foreign_keys=ON; PRAGMA synchronous=") +
                            (full_sync ? "FULL;" : "NORMAL;") + kSchema;
  char* err = nullptr;
  if (sqlite3_exec(db_, setup.c_str(), nullptr, nullptr, &err) != SQLITE_OK) {
    const std::string msg = err ? err : "unknown error";
    sqlite3_free(err);
    sqlite3_close(db_);
    db_ = nullptr;
    throw RecordError("db: cannot set up '" + path + "': " + msg);
  }
}

ProductionRecord::~ProductionRecord() {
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
                "INSERT INTO jobs (status, created_at, seed, lb_steps, predicted_steps, controller) "
                "VALUES ('running', ?, ?, ?, ?, ?)");
    s.bind(1, unix_now());
    if (seed)
      s.bind(2, static_cast<std::int64_t>(*seed));
    else
      s.bind_null(2);
    s.bind(3, std::int64_t{lb_steps}).bind(4, std::int64_t{predicted_steps}).bind(5, controller);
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

std::error_code ProductionRecord::finish_job(std::int64_t job, const std::string& status, int makespan_steps) {
  Statement s(db_, "UPDATE jobs SET status=?, finished_at=?, makespan_steps=? WHERE id=?");
  s.bind(1, status).bind(2, unix_now()).bind(3, std::int64_t{makespan_steps}).bind(4, job);
  return done_or_error(s);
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

std::vector<PlateRow> ProductionRecord::plates_of(std::int64_t job) {
  std::vector<PlateRow> rows;
  Statement s(db_,
              "SELECT idx, side, y, status, started_at, done_at, started_step, done_step, gripper, welder "
              "FROM plates WHERE job_id=? ORDER BY idx");
  s.bind(1, job);
  while (s.step() == SQLITE_ROW) {
    PlateRow r;
    r.index = static_cast<int>(s.i64(0));
    r.plate.side = static_cast<int>(s.i64(1));
    r.plate.y = s.f64(2);
    r.status = s.text(3);
    r.started_at = s.f64(4);
    r.done_at = s.f64(5);
    r.started_step = s.null(6) ? -1 : static_cast<int>(s.i64(6));
    r.done_step = s.null(7) ? -1 : static_cast<int>(s.i64(7));
    r.gripper = s.text(8);
    r.welder = s.text(9);
    rows.push_back(std::move(r));
  }
  return rows;
}

namespace {
constexpr const char* kJobColumns =
    "SELECT id, status, created_at, finished_at, seed, lb_steps, predicted_steps, makespan_steps, controller "
    "FROM jobs ";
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
  JobRow r;
  {
    Statement s(db_, (std::string(kJobColumns) + "WHERE id=?").c_str());
    s.bind(1, id);
    if (s.step() != SQLITE_ROW) return std::nullopt;
    r.id = s.i64(0);
    r.status = s.text(1);
    r.created_at = s.f64(2);
    r.finished_at = s.f64(3);
    if (!s.null(4)) r.seed = static_cast<std::uint64_t>(s.i64(4));
    r.lb_steps = static_cast<int>(s.i64(5));
    r.predicted_steps = static_cast<int>(s.i64(6));
    r.makespan_steps = static_cast<int>(s.i64(7));
    r.controller = s.text(8);
  }
  r.plates = plates_of(id);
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
