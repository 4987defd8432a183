#include "hbeam/daemon/outbound_queue.hpp"

#include <gtest/gtest.h>

namespace hbeam::daemon {
namespace {

OutboundQueue::Message msg(const char* text) { return std::make_shared<const std::string>(text); }

TEST(OutboundQueue, KeepsTheNewestEventsInOrderAndOnlyTheNewestTelemetry) {
  OutboundQueue q(2);
  EXPECT_TRUE(q.empty());
  EXPECT_FALSE(q.push_event(msg("e1")));
  EXPECT_FALSE(q.push_event(msg("e2")));
  EXPECT_TRUE(q.push_event(msg("e3")));  // full: e1 dropped
  EXPECT_FALSE(q.push_telemetry(msg("t1")));
  EXPECT_TRUE(q.push_telemetry(msg("t2")));  // t1 replaced
  EXPECT_EQ(q.size(), 3U);
  EXPECT_EQ(q.events(), 2U);
  const auto text = [](const OutboundQueue::Message& m) { return m ? *m : std::string("<none>"); };
  EXPECT_EQ(text(q.pop_event()), "e2");
  EXPECT_EQ(text(q.pop_event()), "e3");
  EXPECT_EQ(text(q.pop_event()), "<none>");
  EXPECT_EQ(text(q.take_telemetry()), "t2");
  EXPECT_EQ(text(q.take_telemetry()), "<none>");
  EXPECT_TRUE(q.empty());
  (void)q.push_event(msg("e4"));
  (void)q.push_telemetry(msg("t3"));
  q.clear();
  EXPECT_TRUE(q.empty());
}

}  // namespace
}  // namespace hbeam::daemon
