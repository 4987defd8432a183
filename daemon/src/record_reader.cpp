#include "hbeam/daemon/record_reader.hpp"

#include "hbeam/daemon/realtime.hpp"

#include <sqlite3.h>
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <set>
#include <string_view>
#include <utility>
#include <vector>

#include "hbeam/daemon/production_record.hpp"

namespace hbeam::daemon {

namespace asio = boost::asio;
using nlohmann::json;

namespace {

/// A prepared statement, finalised on scope exit.
class Query {
 public:
  Query(sqlite3* db, const char* sql) { rc_ = sqlite3_prepare_v2(db, sql, -1, &stmt_, nullptr); }
  ~Query() { sqlite3_finalize(stmt_); }
  Query(const Query&) = delete;
  Query& operator=(const Query&) = delete;
  [[nodiscard]] bool ok() const noexcept { return rc_ == SQLITE_OK; }
  [[nodiscard]] sqlite3_stmt* get() const noexcept { return stmt_; }
  void bind(int i, std::int64_t v) {
    if (rc_ == SQLITE_OK) rc_ = sqlite3_bind_int64(stmt_, i, v);
  }
  /// True while there is a row.
  bool row() {
    if (rc_ != SQLITE_OK && rc_ != SQLITE_ROW) return false;
    rc_ = sqlite3_step(stmt_);
    return rc_ == SQLITE_ROW;
  }
  /// True when the rows ended without an error.
  [[nodiscard]] bool done() const noexcept { return rc_ == SQLITE_DONE; }
  [[nodiscard]] int columns() const { return sqlite3_column_count(stmt_); }
  [[nodiscard]] std::string_view name(int c) const {
    const char* n = sqlite3_column_name(stmt_, c);
    return n ? std::string_view(n) : std::string_view();
  }
  [[nodiscard]] bool null(int c) const { return sqlite3_column_type(stmt_, c) == SQLITE_NULL; }
  [[nodiscard]] std::int64_t i64(int c) const { return sqlite3_column_int64(stmt_, c); }
  [[nodiscard]] double f64(int c) const { return sqlite3_column_double(stmt_, c); }
  [[nodiscard]] std::string text(int c) const {
    const unsigned char* t = sqlite3_column_text(stmt_, c);
    return t ? std::string(reinterpret_cast<const char*>(t)) : std::string();
  }
  /// The column as JSON (a blob as null).
  [[nodiscard]] json value(int c) const {
    switch (sqlite3_column_type(stmt_, c)) {
      case SQLITE_INTEGER: return i64(c);
      case SQLITE_FLOAT: return f64(c);
      case SQLITE_TEXT: return text(c);
      default: return nullptr;
    }
  }

 private:
  sqlite3_stmt* stmt_ = nullptr;
  int rc_ = SQLITE_OK;
};

int to_int(std::int64_t v) { return static_cast<int>(std::clamp<std::int64_t>(v, INT32_MIN, INT32_MAX)); }

// The record's own columns, read by name: another release may add columns (shown as extra fields).
const std::set<std::string_view> kJobColumns = {"id",       "status",          "created_at",     "finished_at",
                                                "seed",     "lb_steps",        "predicted_steps", "makespan_steps",
                                                "controller"};

}  // namespace

struct RecordReader::Db {
  explicit Db(const std::string& path) {
    if (sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READONLY | SQLITE_OPEN_NOMUTEX, nullptr) != SQLITE_OK) {
      error = "record: cannot open '" + path + "' to read: " + (db ? sqlite3_errmsg(db) : "out of memory");
      sqlite3_close(db);
      db = nullptr;
      return;
    }
    sqlite3_busy_timeout(db, 2000);
  }
  ~Db() { sqlite3_close(db); }
  Db(const Db&) = delete;
  Db& operator=(const Db&) = delete;
  sqlite3* db = nullptr;
  std::string error;
};

namespace {

std::vector<PlateRow> read_plates(sqlite3* db, std::int64_t job) {
  std::vector<PlateRow> rows;
  Query q(db, "SELECT * FROM plates WHERE job_id=? ORDER BY idx");
  q.bind(1, job);
  while (q.row()) {
    PlateRow r;
    for (int c = 0; c < q.columns(); ++c) {
      const std::string_view n = q.name(c);
      if (n == "idx") r.index = to_int(q.i64(c));
      else if (n == "side") r.plate.side = to_int(q.i64(c));
      else if (n == "y") r.plate.y = q.f64(c);
      else if (n == "status") r.status = q.text(c);
      else if (n == "started_at") r.started_at = q.f64(c);
      else if (n == "done_at") r.done_at = q.f64(c);
      else if (n == "started_step") r.started_step = q.null(c) ? -1 : to_int(q.i64(c));
      else if (n == "done_step") r.done_step = q.null(c) ? -1 : to_int(q.i64(c));
      else if (n == "gripper") r.gripper = q.text(c);
      else if (n == "welder") r.welder = q.text(c);
    }
    rows.push_back(std::move(r));
  }
  return rows;
}

HistoryPage read_page(sqlite3* db, const HistoryQuery& query) {
  HistoryPage page;
  const int limit = std::clamp(query.limit, 1, kMaxHistoryPage);
  // One read transaction: the page is a consistent snapshot while the cell keeps writing (WAL).
  if (sqlite3_exec(db, "BEGIN", nullptr, nullptr, nullptr) != SQLITE_OK) {
    page.error = std::string("record: ") + sqlite3_errmsg(db);
    return page;
  }
  std::size_t bytes = 0;
  std::int64_t last_id = 0;
  bool more = false;
  {
    Query q(db, "SELECT * FROM jobs WHERE (?1 <= 0 OR id < ?1) ORDER BY id DESC LIMIT ?2");
    q.bind(1, query.cursor);
    q.bind(2, std::int64_t{limit} + 1);  // one more tells whether another page exists
    if (!q.ok()) page.error = std::string("record: ") + sqlite3_errmsg(db);
    int taken = 0;
    while (page.error.empty() && q.row()) {
      if (taken == limit) {
        more = true;
        break;
      }
      JobRow r = job_row_from(q.get());  // the record's figures (active, downtime, restarts, paused)
      json extra = json::object();
      for (int c = 0; c < q.columns(); ++c) {
        const std::string_view n = q.name(c);
        if (n == "id") r.id = q.i64(c);
        else if (n == "status") r.status = q.text(c);
        else if (n == "created_at") r.created_at = q.f64(c);
        else if (n == "finished_at") r.finished_at = q.f64(c);
        else if (n == "seed") { if (!q.null(c)) r.seed = static_cast<std::uint64_t>(q.i64(c)); }
        else if (n == "lb_steps") r.lb_steps = to_int(q.i64(c));
        else if (n == "predicted_steps") r.predicted_steps = to_int(q.i64(c));
        else if (n == "makespan_steps") r.makespan_steps = to_int(q.i64(c));
        else if (n == "controller") r.controller = q.text(c);
        else extra[std::string(n)] = q.value(c);
      }
      r.plates = read_plates(db, r.id);
      json j = r.to_json();
      for (const auto& [k, v] : extra.items())
        if (!j.contains(k)) j[k] = v;
      const std::size_t size = j.dump(-1, ' ', false, json::error_handler_t::replace).size() + 1;
      if (taken > 0 && bytes + size > kMaxHistoryBytes) {  // the byte budget ends the page early
        more = true;
        break;
      }
      bytes += size;
      last_id = r.id;
      page.jobs.push_back(std::move(j));
      ++taken;
    }
    if (page.error.empty() && !more && !q.done()) page.error = std::string("record: ") + sqlite3_errmsg(db);
  }
  (void)sqlite3_exec(db, "COMMIT", nullptr, nullptr, nullptr);
  if (!page.error.empty()) {
    page.jobs = json::array();
    return page;
  }
  if (more) page.next_cursor = last_id;
  return page;
}

}  // namespace

RecordReader::RecordReader(std::string path)
    : path_(std::move(path)), pending_(std::make_shared<std::atomic<std::size_t>>(0)) {
  work_.emplace(asio::make_work_guard(worker_io_));
  worker_ = std::thread([this] {
    // Per-thread nice on Linux; failing to lower our own priority is harmless.
    leave_realtime();
    (void)::setpriority(PRIO_PROCESS, static_cast<id_t>(::gettid()), 10);
    worker_io_.run();
  });
}

RecordReader::~RecordReader() {
  worker_io_.stop();  // queued queries are dropped; the one running finishes first
  if (worker_.joinable()) worker_.join();
}

HistoryPage RecordReader::history(const HistoryQuery& query) {
  if (!db_) db_ = std::make_unique<Db>(path_);
  if (!db_->db) {
    HistoryPage failed;
    failed.error = db_->error;
    db_.reset();  // try again next time: the file may appear
    return failed;
  }
  return read_page(db_->db, query);
}

void RecordReader::async_history(const HistoryQuery& query, Formatter format, asio::any_io_executor reply_to,
                                 TextHandler done) {
  pending_->fetch_add(1);
  asio::post(worker_io_, [this, query, format = std::move(format), reply_to = std::move(reply_to),
                          done = std::move(done), pending = pending_]() mutable {
    std::string text = format(history(query));
    pending->fetch_sub(1);
    asio::post(reply_to, [done = std::move(done), text = std::move(text)]() mutable { done(std::move(text)); });
  });
}

std::size_t RecordReader::pending() const noexcept { return pending_->load(); }

}  // namespace hbeam::daemon
