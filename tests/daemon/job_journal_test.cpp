// The journal's one order: the record first, then the event. Whoever hears of a plate done or a
// fault finds it already in the record; what the record refuses is never told.
#include "hbeam/daemon/job_journal.hpp"

#include <gtest/gtest.h>

#include <chrono>
#include <map>
#include <thread>
#include <vector>

#include "hbeam/sim/job_generator.hpp"
#include "test_support.hpp"

namespace hbeam::daemon {
namespace {

const std::array<std::string, sim::kAgentCount> kNames{"G", "W1", "W2", "W3", "W4"};

TEST(JobJournal, APlateDoneAndAFaultAreInTheRecordBeforeAnyoneHearsOfThem) {
  test::TempDir dir;
  ProductionRecord record(dir.file("r.db"), false);
  JobJournal journal(record, kNames, 0.1);
  std::vector<std::string> heard;
  journal.set_sink([&](const nlohmann::json& e) {
    const std::string name = e["event"];
    heard.push_back(name);
    EXPECT_TRUE(e.contains("t"));
    const auto row = record.job(e.value("job", std::int64_t{1}));
    ASSERT_TRUE(row) << name;
    if (name == "plate.done") {
      EXPECT_EQ(row->plates[0].status, "done");
    }
    if (name == "plate.start") {
      EXPECT_EQ(row->plates[0].status, "in_progress");
    }
    if (name == "fault") {
      EXPECT_TRUE(record.latched_stop());
    }
    if (name == "job.done") {
      EXPECT_EQ(row->status, "done");
    }
  });
  const sim::CellParams params;
  ActiveJob j = ActiveJob::fresh(sim::generate_job(2, 4, params), 4, params);
  ASSERT_FALSE(journal.create_job(j, "planner"));
  EXPECT_GT(j.id, 0);
  journal.job_started(j, "planner");
  j.step = 40;
  ASSERT_FALSE(journal.record_plate_start(j, 0, 3));
  journal.announce_plate_start(j, 0, 3);
  j.step = 60;
  ASSERT_FALSE(journal.record_plate_done(j, 0, 3));
  ++j.plates_done;
  journal.announce_plate_done(j, 0, 3);
  const nlohmann::json fault = journal.record_fault(j.id, "estop", "test");
  EXPECT_EQ(fault["code"], "estop");
  journal.announce_fault(j.id, "estop", "test");
  journal.fault_reset(j.id, fault);
  EXPECT_FALSE(record.latched_stop());
  j.step = 90;
  const nlohmann::json last = journal.record_job_end(j, true, "planner");
  EXPECT_EQ(last["status"], "done");
  EXPECT_DOUBLE_EQ(last["makespan_s"].get<double>(), last["makespan_steps"].get<int>() * 0.1);
  journal.announce_job_end(last);
  EXPECT_EQ(heard, (std::vector<std::string>{"job.start", "plate.start", "plate.done", "fault", "fault.reset",
                                             "job.done"}));
}

TEST(JobJournal, WhatTheRecordRefusesIsNotRecordedTwiceNorTold) {
  test::TempDir dir;
  ProductionRecord record(dir.file("r.db"), false);
  JobJournal journal(record, kNames, 0.1);
  int heard = 0;
  journal.set_sink([&](const nlohmann::json&) { ++heard; });
  const sim::CellParams params;
  ActiveJob j = ActiveJob::fresh(sim::generate_job(2, 5, params), 5, params);
  ASSERT_FALSE(journal.create_job(j, "planner"));
  EXPECT_TRUE(journal.record_plate_done(j, 1, 1)) << "never started: cannot be done";
  ASSERT_FALSE(journal.record_plate_start(j, 1, 1));
  ASSERT_FALSE(journal.record_plate_done(j, 1, 1));
  EXPECT_TRUE(journal.record_plate_done(j, 1, 1)) << "done once";
  EXPECT_EQ(heard, 0) << "recording tells nobody: the cell announces once it shows the change";
}

TEST(JobJournal, WithFullSyncNothingIsToldBeforeItIsOnTheDisk) {
  test::TempDir dir;
  ProductionRecord record(dir.file("r.db"), true);
  JobJournal journal(record, kNames, 0.1);
  std::map<std::string, std::uint64_t> committed;  // event -> the record's commits when it was announced
  std::vector<std::string> heard;
  journal.set_sink([&](const nlohmann::json& e) {
    const std::string name = e["event"];
    heard.push_back(name);
    EXPECT_GE(record.durable_seq(), committed[name]) << name << " told before its record was durable";
  });
  const sim::CellParams params;
  ActiveJob j = ActiveJob::fresh(sim::generate_job(2, 4, params), 4, params);
  ASSERT_FALSE(journal.create_job(j, "planner"));
  journal.job_started(j, "planner");
  committed["job.start"] = record.commit_seq();
  ASSERT_FALSE(journal.record_plate_start(j, 0, 1));
  ASSERT_FALSE(journal.record_plate_done(j, 0, 1));
  ++j.plates_done;
  committed["plate.done"] = record.commit_seq();
  journal.announce_plate_done(j, 0, 1);
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(10);
  while (journal.waiting() > 0 && std::chrono::steady_clock::now() < deadline) {
    journal.on_durable(record.durable_seq());  // the Cell does this when the syncer posts
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  EXPECT_EQ(heard, (std::vector<std::string>{"job.start", "plate.done"}));
}

}  // namespace
}  // namespace hbeam::daemon
