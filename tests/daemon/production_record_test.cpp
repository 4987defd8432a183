// The production record: jobs, plates through pending / in progress / done, faults, events.

#include "hbeam/daemon/production_record.hpp"

#include <gtest/gtest.h>

#include "test_support.hpp"

namespace hbeam::daemon {
namespace {

sim::Job two_plates() {
  sim::Job j;
  j.push_back({0, 1.25});
  j.push_back({1, 6.4});
  return j;
}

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

}  // namespace
}  // namespace hbeam::daemon
