// Durability off the loop's thread: the syncer makes requested commits durable and says so; a file it
// cannot open is an error told, not a crash; the record counts its commits and the syncer catches up.
#include "hbeam/daemon/wal_syncer.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <fstream>
#include <thread>

#include "hbeam/daemon/production_record.hpp"
#include "hbeam/sim/job_generator.hpp"
#include "test_support.hpp"

namespace hbeam::daemon {
namespace {

using namespace std::chrono_literals;

// Waits (bounded) until done() holds.
template <class Done>
bool eventually(Done done) {
  const auto deadline = std::chrono::steady_clock::now() + 10s;
  while (!done()) {
    if (std::chrono::steady_clock::now() > deadline) return false;
    std::this_thread::sleep_for(1ms);
  }
  return true;
}

TEST(WalSyncer, SyncsWhatIsAskedForAndSaysSo) {
  test::TempDir dir;
  const std::string path = dir.file("log");
  std::ofstream(path) << "bytes";
  WalSyncer s(path);
  std::atomic<std::uint64_t> told{0};
  s.set_on_durable([&](std::uint64_t seq, std::error_code ec) {
    EXPECT_FALSE(ec) << ec.message();
    told = seq;
  });
  s.request(3);
  s.request(2);  // older: nothing more to do
  ASSERT_TRUE(eventually([&] { return s.synced() == 3 && told == 3; }));
  s.request(7);
  ASSERT_TRUE(eventually([&] { return s.synced() == 7; }));
  EXPECT_EQ(s.failures(), 0U);
}

TEST(WalSyncer, AFileItCannotOpenIsAnErrorToldOnce) {
  test::TempDir dir;
  WalSyncer s(dir.file("missing/log"));
  std::atomic<int> errors{0};
  s.set_on_durable([&](std::uint64_t, std::error_code ec) {
    if (ec) ++errors;
  });
  s.request(1);
  ASSERT_TRUE(eventually([&] { return errors.load() == 1; }));
  EXPECT_EQ(s.synced(), 0U) << "nothing was made durable";
  EXPECT_EQ(s.failures(), 1U);
}

TEST(ProductionRecord, WithFullSyncEveryCommitBecomesDurableOffTheCallersThread) {
  test::TempDir dir;
  ProductionRecord record(dir.file("r.db"), true);
  std::atomic<std::uint64_t> told{0};
  record.set_on_durable([&](std::uint64_t seq, std::error_code ec) {
    EXPECT_FALSE(ec) << ec.message();
    told = seq;
  });
  const std::uint64_t before = record.commit_seq();
  std::int64_t id = 0;
  ASSERT_FALSE(record.create_job(sim::generate_job(2, 1, sim::CellParams{}), 1, 100, 0, "planner", id));
  ASSERT_FALSE(record.add_event(id, "job.start", -1, "{}"));
  EXPECT_EQ(record.commit_seq(), before + 2);
  ASSERT_TRUE(eventually([&] { return record.durable_seq() == record.commit_seq(); }));
  ASSERT_TRUE(eventually([&] { return told.load() == record.commit_seq(); }));
}

TEST(ProductionRecord, WithoutFullSyncACommitIsAsDurableAsItGets) {
  test::TempDir dir;
  ProductionRecord record(dir.file("r.db"), false);
  std::int64_t id = 0;
  ASSERT_FALSE(record.create_job(sim::generate_job(1, 1, sim::CellParams{}), 1, 100, 0, "planner", id));
  EXPECT_GT(record.commit_seq(), 0U);
  EXPECT_EQ(record.durable_seq(), record.commit_seq());
}

}  // namespace
}  // namespace hbeam::daemon
