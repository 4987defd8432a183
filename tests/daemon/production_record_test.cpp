// The production record: jobs, plates through pending / in progress / done, faults, events; files
// 0600; a damaged record refused; the schema migrated; makespan with restarts and downtime; sticky stops.

#include "hbeam/daemon/record_reader.hpp"  // first: Asio headers

#include <gtest/gtest.h>
#include <sqlite3.h>
#include <sys/stat.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <thread>

#include "hbeam/daemon/production_record.hpp"
#include "test_support.hpp"

namespace hbeam::daemon {
namespace {

using namespace std::chrono_literals;

sim::Job two_plates() {
  sim::Job j;
  j.push_back({0, 1.25});
  j.push_back({1, 6.4});
  return j;
}

/// Runs SQL on a database file with a connection of its own; false on error.
bool exec_sql(const std::string& path, const std::string& sql) {
  sqlite3* h = nullptr;
  bool ok = sqlite3_open_v2(path.c_str(), &h, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE, nullptr) == SQLITE_OK &&
            sqlite3_exec(h, sql.c_str(), nullptr, nullptr, nullptr) == SQLITE_OK;
  sqlite3_close(h);
  return ok;
}

/// Permission bits of a file (-1 when it is not there).
int mode_of(const std::string& path) {
  struct stat st {};
  return ::stat(path.c_str(), &st) == 0 ? static_cast<int>(st.st_mode & 0777) : -1;
}

/// A file's bytes.
std::string bytes_of(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

/// Sleeps at least d: wall time that the record must count as cell time (lower bounds only).
void let_time_pass(std::chrono::milliseconds d) { std::this_thread::sleep_for(d); }

TEST(ProductionRecord, PlatesGoPendingInProgressDoneOnce) {
  test::TempDir dir;
  const std::string path = dir.file("r.db");
  std::int64_t id = 0;
  {
    ProductionRecord rec(path, true);
    ASSERT_FALSE(rec.create_job(two_plates(), 5, 96, 100, "planner", id));
    EXPECT_EQ(id, 1);
    ASSERT_FALSE(rec.start_plate(id, 1, "G", "W4", 10));
    ASSERT_FALSE(rec.finish_plate(id, 1, 31));
    // Done is final: neither started again nor finished twice.
    EXPECT_TRUE(rec.start_plate(id, 1, "G", "W3", 40));
    EXPECT_TRUE(rec.finish_plate(id, 1, 41));
    // A plate that was never started cannot be finished.
    EXPECT_TRUE(rec.finish_plate(id, 0, 41));
    ASSERT_FALSE(rec.start_plate(id, 0, "G", "W1", 50));
    ASSERT_FALSE(rec.revert_plate(id, 0));
    std::int64_t fault = 0;
    ASSERT_FALSE(rec.add_fault(id, "estop", "test", fault));
    EXPECT_EQ(fault, 1);
    ASSERT_FALSE(rec.add_event(id, "plate.done", 1, "{}"));
  }
  ProductionRecord rec(path, false);
  const auto job = rec.unfinished_job();
  ASSERT_TRUE(job);
  EXPECT_EQ(job->id, id);
  ASSERT_TRUE(job->seed);
  EXPECT_EQ(*job->seed, 5U);
  EXPECT_EQ(job->lb_steps, 96);
  ASSERT_EQ(job->plates.size(), 2U);
  EXPECT_EQ(job->plates[0].status, "pending");
  EXPECT_EQ(job->plates[1].status, "done");
  EXPECT_EQ(job->plates[1].welder, "W4");
  EXPECT_EQ(job->plates[1].done_step, 31);
  EXPECT_DOUBLE_EQ(job->plates[1].plate.y, 6.4);
  EXPECT_EQ(job->job().size(), 2U);
  ASSERT_FALSE(rec.finish_job(id, "done", 120));
  EXPECT_FALSE(rec.unfinished_job());
  const auto h = rec.history(10);
  ASSERT_EQ(h.size(), 1U);
  EXPECT_EQ(h[0].makespan_steps, 120);
  EXPECT_EQ(h[0].to_json()["plates_done"], 1);
  EXPECT_EQ(test::query(path, "PRAGMA journal_mode")[0][0], "wal");
  EXPECT_THROW(ProductionRecord(dir.file("no/such/dir/r.db"), true), RecordError);
}

TEST(ProductionRecord, FilesAreCreatedOwnerOnly) {
  test::TempDir dir;
  const std::string path = dir.file("r.db");
  const mode_t old_umask = ::umask(022);  // the usual umask, which would give 0644
  {
    ProductionRecord rec(path, true);
    std::int64_t id = 0;
    ASSERT_FALSE(rec.create_job(two_plates(), 1, 96, 100, "planner", id));
    // While open, the WAL and its index exist: both private too.
    EXPECT_EQ(mode_of(path), 0600);
    EXPECT_EQ(mode_of(path + "-wal"), 0600);
    EXPECT_EQ(mode_of(path + "-shm"), 0600);
  }
  // A record made 0644 by an older hbeamd (or by hand) is narrowed at open, with its WAL files.
  const std::string old_path = dir.file("old.db");
  ASSERT_TRUE(exec_sql(old_path, "PRAGMA journal_mode=WAL; CREATE TABLE t (x); INSERT INTO t VALUES (1);"));
  ASSERT_EQ(::chmod(old_path.c_str(), 0644), 0);
  {
    ProductionRecord rec(old_path, false);
    EXPECT_EQ(mode_of(old_path), 0600);
    if (mode_of(old_path + "-wal") >= 0) {
      EXPECT_EQ(mode_of(old_path + "-wal"), 0600);
    }
  }
  ::umask(old_umask);
  // Never through a symlink.
  const std::string link = dir.file("link.db");
  std::filesystem::create_symlink(path, link);
  try {
    ProductionRecord rec(link, false);
    ADD_FAILURE() << "a symlinked record was opened";
  } catch (const RecordError& e) {
    EXPECT_NE(std::string(e.what()).find(link), std::string::npos) << e.what();
  }
}

TEST(ProductionRecord, DamagedRecordIsRefusedNamingTheFileAndLeftUntouched) {
  test::TempDir dir;
  const std::string path = dir.file("r.db");
  {
    ProductionRecord rec(path, false);
    sim::Job job;
    for (int i = 0; i < 16; ++i) job.push_back({i % 2, 0.5 + 0.4 * i});
    for (int k = 0; k < 200; ++k) {
      std::int64_t id = 0;
      ASSERT_FALSE(rec.create_job(job, static_cast<std::uint64_t>(k), 500, 510, "planner", id));
      ASSERT_FALSE(rec.add_event(id, "job.start", -1, std::string(200, 'x')));
    }
  }  // closed: checkpointed into the main file
  const auto page_size = std::stoul(test::query(path, "PRAGMA page_size")[0][0]);
  const auto pages = std::filesystem::file_size(path) / page_size;
  ASSERT_GE(pages, 16U) << "the record is too small to have a middle";
  {
    // A 4 KiB garbage page at a page boundary in the middle of the file.
    std::fstream f(path, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(static_cast<std::streamoff>(pages / 2 * page_size));
    std::string garbage(4096, '\0');
    std::uint32_t x = 12345;
    for (auto& c : garbage) {
      x = x * 1664525U + 1013904223U;
      c = static_cast<char>(x >> 24);
    }
    f.write(garbage.data(), static_cast<std::streamsize>(garbage.size()));
  }
  const std::string before = bytes_of(path);
  try {
    ProductionRecord rec(path, true);
    ADD_FAILURE() << "a damaged record was opened";
  } catch (const RecordError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find(path), std::string::npos) << what;
    EXPECT_NE(what.find("quick_check"), std::string::npos) << what;
  }
  EXPECT_EQ(bytes_of(path), before) << "the damaged record was written to";
  // Reading a WAL-mode file opens its (empty) WAL; nothing may be in it.
  if (std::filesystem::exists(path + "-wal")) {
    EXPECT_EQ(std::filesystem::file_size(path + "-wal"), 0U) << "the damaged record was written to";
  }
  // A file that is no database at all is refused the same way.
  const std::string junk = dir.file("junk.db");
  std::ofstream(junk, std::ios::binary) << std::string(8192, 'j');
  EXPECT_THROW(ProductionRecord(junk, false), RecordError);
  EXPECT_EQ(bytes_of(junk), std::string(8192, 'j'));
}

TEST(ProductionRecord, OldRecordIsMigratedAndStaysReadable) {
  test::TempDir dir;
  const std::string path = dir.file("r.db");
  // The schema of version 0 (no user_version), one job finished and one left running.
  ASSERT_TRUE(exec_sql(path, R"sql(
    CREATE TABLE jobs (id INTEGER PRIMARY KEY AUTOINCREMENT, status TEXT NOT NULL, created_at REAL NOT NULL,
      finished_at REAL, seed INTEGER, lb_steps INTEGER NOT NULL, predicted_steps INTEGER NOT NULL DEFAULT 0,
      makespan_steps INTEGER, controller TEXT NOT NULL);
    CREATE TABLE plates (job_id INTEGER NOT NULL REFERENCES jobs(id), idx INTEGER NOT NULL, side INTEGER NOT NULL,
      y REAL NOT NULL, status TEXT NOT NULL CHECK (status IN ('pending', 'in_progress', 'done')), started_at REAL,
      done_at REAL, started_step INTEGER, done_step INTEGER, gripper TEXT, welder TEXT, PRIMARY KEY (job_id, idx));
    CREATE TABLE faults (id INTEGER PRIMARY KEY AUTOINCREMENT, job_id INTEGER, at REAL NOT NULL, code TEXT NOT NULL,
      message TEXT NOT NULL, cleared_at REAL);
    CREATE TABLE events (id INTEGER PRIMARY KEY AUTOINCREMENT, job_id INTEGER, at REAL NOT NULL, kind TEXT NOT NULL,
      plate INTEGER, detail TEXT);
    INSERT INTO jobs VALUES (1, 'done', 1000.0, 1060.0, 3, 96, 100, 722, 'planner');
    INSERT INTO plates VALUES (1, 0, 0, 1.25, 'done', 1001.0, 1050.0, 10, 700, 'G', 'W1');
    INSERT INTO jobs VALUES (2, 'running', 2000.0, NULL, 4, 96, 100, NULL, 'planner');
    INSERT INTO plates VALUES (2, 0, 0, 1.25, 'pending', NULL, NULL, NULL, NULL, NULL, NULL);
  )sql"));
  ProductionRecord rec(path, false);
  EXPECT_EQ(test::query(path, "PRAGMA user_version")[0][0], std::to_string(kRecordSchemaVersion));
  const auto old = rec.job(1);
  ASSERT_TRUE(old);
  EXPECT_EQ(old->makespan_steps, 722);
  EXPECT_EQ(old->plates.size(), 1U);
  EXPECT_FALSE(old->active_steps) << "what an older hbeamd did not measure stays unknown";
  EXPECT_TRUE(old->to_json()["active_steps"].is_null());
  EXPECT_EQ(old->to_json()["makespan_steps"], 722);
  const auto running = rec.unfinished_job();
  ASSERT_TRUE(running);
  EXPECT_EQ(running->id, 2);
  ASSERT_FALSE(rec.finish_job(2, "done", 300));
  const auto done = rec.job(2);
  ASSERT_TRUE(done && done->active_steps);
  EXPECT_EQ(*done->active_steps, 300);
  EXPECT_EQ(done->makespan_steps, 300 + done->downtime_steps.value_or(-1));
  // Opening it again changes nothing; a record from a newer hbeamd is refused untouched.
  EXPECT_NO_THROW(ProductionRecord(path, false));
  const std::string newer = dir.file("newer.db");
  ASSERT_TRUE(exec_sql(newer, "CREATE TABLE x (y); PRAGMA user_version=99;"));
  try {
    ProductionRecord r(newer, false);
    ADD_FAILURE() << "a newer record was opened";
  } catch (const RecordError& e) {
    EXPECT_NE(std::string(e.what()).find(newer), std::string::npos) << e.what();
  }
  EXPECT_EQ(test::query(newer, "SELECT count(*) FROM sqlite_master WHERE name='jobs'")[0][0], "0");
}

TEST(ProductionRecord, UninterruptedJobMakespanIsItsSteps) {
  test::TempDir dir;
  ProductionRecord rec(dir.file("r.db"), false);
  rec.set_cell_clock(0.1, 20.0);
  std::int64_t id = 0;
  ASSERT_FALSE(rec.create_job(two_plates(), std::nullopt, 96, 100, "planner", id));
  ASSERT_FALSE(rec.record_job_progress(id, 50));
  ASSERT_FALSE(rec.finish_job(id, "done", 140));
  const auto j = rec.job(id);
  ASSERT_TRUE(j);
  EXPECT_EQ(j->makespan_steps, 140);
  EXPECT_EQ(j->active_steps, 140);
  EXPECT_EQ(j->downtime_steps, 0);
  EXPECT_EQ(j->restarts, 0);
  EXPECT_FALSE(j->paused);
  ASSERT_TRUE(j->elapsed_steps);
  EXPECT_GE(*j->elapsed_steps, 0);
  // Checkpoints only for running jobs; a job is finished once.
  EXPECT_TRUE(rec.record_job_progress(id, 150));
  EXPECT_TRUE(rec.finish_job(id, "done", 150));
  const auto json = j->to_json();
  for (const char* key : {"id", "status", "plates_total", "plates_done", "makespan_steps", "lb_steps",
                          "predicted_steps", "controller", "seed", "active_steps", "downtime_steps", "downtime_s",
                          "elapsed_steps", "restarts", "paused", "stop_reason"})
    EXPECT_TRUE(json.contains(key)) << key;
}

TEST(ProductionRecord, MakespanAfterARestartCountsTheLostWorkAndTheDowntime) {
  test::TempDir dir;
  const std::string path = dir.file("r.db");
  constexpr double kScale = 100.0;  // 1 ms of wall time is 1 step of 0.1 s
  std::int64_t id = 0;
  {
    ProductionRecord rec(path, true);
    rec.set_cell_clock(0.1, kScale);
    ASSERT_FALSE(rec.create_job(two_plates(), 7, 96, 100, "planner", id));
    ASSERT_FALSE(rec.start_plate(id, 0, "G", "W1", 200));
    ASSERT_FALSE(rec.finish_plate_with_event(id, 0, 250, "{}"));
    ASSERT_FALSE(rec.record_job_progress(id, 300));
  }  // the daemon dies at step 300 or a little later
  let_time_pass(30ms);
  ProductionRecord rec(path, true);
  rec.set_cell_clock(0.1, kScale);
  auto j = rec.unfinished_job();
  ASSERT_TRUE(j);
  ASSERT_FALSE(rec.note_restart(id, 250));  // the Cell resumes at its last plate done
  j = rec.unfinished_job();
  ASSERT_TRUE(j);
  EXPECT_EQ(j->restarts, 1);
  EXPECT_TRUE(j->paused) << "a restarted job comes up stopped";
  EXPECT_EQ(j->stop_reason, "restart");
  EXPECT_EQ(j->active_steps, 300) << "the steps run before the restart count";
  ASSERT_TRUE(j->downtime_s);
  EXPECT_GE(*j->downtime_s, 0.030 * kScale);
  let_time_pass(20ms);  // stopped until the operator resumes
  ASSERT_FALSE(rec.set_job_paused(id, false));
  ASSERT_FALSE(rec.start_plate(id, 1, "G", "W4", 260));
  ASSERT_FALSE(rec.finish_plate_with_event(id, 1, 400, "{}"));
  ASSERT_FALSE(rec.finish_job(id, "done", 450));
  const auto done = rec.job(id);
  ASSERT_TRUE(done && done->active_steps && done->downtime_steps && done->downtime_s && done->elapsed_steps);
  EXPECT_EQ(*done->active_steps, 300 + (450 - 250));
  EXPECT_GE(*done->downtime_s, 0.050 * kScale) << "the daemon's absence and the stop after it";
  EXPECT_EQ(done->makespan_steps, *done->active_steps + *done->downtime_steps);
  EXPECT_GT(done->makespan_steps, 450) << "not just the steps counted since the restart";
  EXPECT_GE(*done->elapsed_steps, *done->downtime_steps);
  EXPECT_EQ(done->restarts, 1);
  EXPECT_FALSE(done->paused);
  EXPECT_EQ(done->to_json()["restarts"], 1);
  // History read off the control thread shows the same figures.
  RecordReader reader(path);
  const auto page = reader.history({});
  ASSERT_TRUE(page.error.empty()) << page.error;
  ASSERT_EQ(page.jobs.size(), 1U);
  EXPECT_EQ(page.jobs[0]["restarts"], 1);
  EXPECT_EQ(page.jobs[0]["active_steps"], *done->active_steps);
  EXPECT_EQ(page.jobs[0]["downtime_steps"], *done->downtime_steps);
  EXPECT_EQ(page.jobs[0]["makespan_steps"], done->makespan_steps);
  EXPECT_EQ(page.jobs[0]["paused"], false);
}

TEST(ProductionRecord, RestartCountsTheLastPlateDoneWhenItIsNewerThanTheCheckpoint) {
  test::TempDir dir;
  const std::string path = dir.file("r.db");
  std::int64_t id = 0;
  {
    ProductionRecord rec(path, false);
    ASSERT_FALSE(rec.create_job(two_plates(), 7, 96, 100, "planner", id));
    ASSERT_FALSE(rec.record_job_progress(id, 100));
    let_time_pass(2ms);
    ASSERT_FALSE(rec.start_plate(id, 0, "G", "W1", 110));
    ASSERT_FALSE(rec.finish_plate_with_event(id, 0, 140, "{}"));
  }
  ProductionRecord rec(path, false);
  ASSERT_FALSE(rec.note_restart(id, 140));
  ASSERT_FALSE(rec.note_restart(id, 140));  // a second crash before anyone resumed
  const auto j = rec.unfinished_job();
  ASSERT_TRUE(j);
  EXPECT_EQ(j->active_steps, 140);
  EXPECT_EQ(j->restarts, 2);
  EXPECT_TRUE(j->paused);
}

TEST(ProductionRecord, StopsAreStickyAcrossRestarts) {
  test::TempDir dir;
  const std::string path = dir.file("r.db");
  std::int64_t id = 0;
  std::int64_t fault = 0;
  {
    ProductionRecord rec(path, true);
    EXPECT_FALSE(rec.latched_stop());
    ASSERT_FALSE(rec.create_job(two_plates(), 7, 96, 100, "planner", id));
    ASSERT_FALSE(rec.record_stop(id, "estop", "operator pressed it", fault));
    EXPECT_GT(fault, 0);
  }
  {
    ProductionRecord rec(path, true);
    const auto stop = rec.latched_stop();
    ASSERT_TRUE(stop);
    EXPECT_EQ(stop->id, fault);
    EXPECT_EQ(stop->job, id);
    EXPECT_EQ(stop->code, "estop");
    EXPECT_EQ(stop->message, "operator pressed it");
    EXPECT_EQ(stop->to_json()["code"], "estop");
    auto j = rec.unfinished_job();
    ASSERT_TRUE(j);
    EXPECT_TRUE(j->paused);
    EXPECT_EQ(j->stop_reason, "estop");
    ASSERT_FALSE(rec.note_restart(id, 0));
    EXPECT_EQ(rec.unfinished_job()->stop_reason, "estop") << "the restart keeps the first reason";
    // A second stop while latched adds its row; the first one is what latched.
    std::int64_t second = 0;
    ASSERT_FALSE(rec.record_stop(id, "alert", "twin: risk", second));
    EXPECT_EQ(rec.latched_stop()->id, fault);
    // reset clears the faults; the job stays stopped until resumed.
    ASSERT_FALSE(rec.clear_faults());
    EXPECT_FALSE(rec.latched_stop());
    EXPECT_TRUE(rec.unfinished_job()->paused);
  }
  {
    ProductionRecord rec(path, true);
    EXPECT_FALSE(rec.latched_stop());
    EXPECT_TRUE(rec.unfinished_job()->paused);
    ASSERT_FALSE(rec.set_job_paused(id, false));
    EXPECT_FALSE(rec.unfinished_job()->paused);
    ASSERT_FALSE(rec.set_job_paused(id, true, "pause"));
    ASSERT_FALSE(rec.set_job_paused(id, true, "again"));  // already stopped: left alone
  }
  {
    ProductionRecord rec(path, true);
    const auto j = rec.unfinished_job();
    ASSERT_TRUE(j);
    EXPECT_TRUE(j->paused);
    EXPECT_EQ(j->stop_reason, "pause");
    EXPECT_FALSE(rec.latched_stop()) << "a pause needs a resume, not a reset";
    // A stop with no job still latches.
    std::int64_t idle = 0;
    ASSERT_FALSE(rec.record_stop(0, "shutdown", "SIGTERM", idle));
    EXPECT_EQ(rec.latched_stop()->job, 0);
    EXPECT_TRUE(rec.set_job_paused(999, true));
  }
}

}  // namespace
}  // namespace hbeam::daemon
