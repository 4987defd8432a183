// Which lookahead answers still apply. On a slow PC (the sanitizer builds, a loaded IPC) a rollout
// can outlast the requests made after it; when only the newest request's answer counted, a model
// that would time out was never caught by the lookahead at all (every answer arrived stale).
#include "hbeam/daemon/controller_selector.hpp"

// GCC 12 reports -Wnull-dereference inside Asio's executor comparison once inlined in this file.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wnull-dereference"
#endif

#include <gtest/gtest.h>

#include <boost/asio/io_context.hpp>

#include "hbeam/sim/job.hpp"

namespace hbeam::daemon {
namespace {

struct Selector {
  boost::asio::io_context io;
  DaemonConfig config = [] {
    DaemonConfig c;
    c.controller = "fixed";  // a primary the planner may replace
    return c;
  }();
  ControllerSelector selector{io.get_executor(), config, [](const LookaheadResult&) {}};
  sim::Job job = [] {
    sim::Job j;
    j.push_back({0, 2.0});
    return j;
  }();
  sim::CellState state;

  std::uint64_t submit(bool at_start) { return selector.submit_lookahead(job, state, at_start); }
};

TEST(ControllerSelector, AnAnswerOutrunByNewerRequestsStillApplies) {
  Selector s;
  const auto first = s.submit(true);
  const auto second = s.submit(false);
  const auto third = s.submit(false);
  EXPECT_TRUE(s.selector.take(second)) << "the newest answer in, though a newer request is out";
  EXPECT_FALSE(s.selector.take(first)) << "older than an answer already taken";
  EXPECT_FALSE(s.selector.take(second)) << "taken once";
  EXPECT_TRUE(s.selector.take(third));
  EXPECT_FALSE(s.selector.take(third + 1)) << "never asked for";
}

TEST(ControllerSelector, AnswersForAReplacedControllerOrAnEarlierJobDoNotApply) {
  Selector s;
  (void)s.submit(true);
  const auto before_fallback = s.submit(false);
  (void)s.selector.fall_back("test");
  EXPECT_FALSE(s.selector.take(before_fallback)) << "the primary's prediction, the planner decides now";
  const auto planner = s.submit(false);
  s.selector.restore_primary();
  const auto next_job = s.submit(true);
  EXPECT_FALSE(s.selector.take(planner)) << "the last job's";
  EXPECT_TRUE(s.selector.take(next_job));
}

}  // namespace
}  // namespace hbeam::daemon
