#include "hbeam/protocol/transaction_tracker.hpp"

#include <gtest/gtest.h>

namespace hbeam::protocol {
namespace {

FrameHeader reply(std::uint16_t txn, FunctionCode fn, MessageKind kind = MessageKind::kResponse) {
  return FrameHeader{kind, txn, 0, fn, 0};
}

TEST(TransactionTracker, MatchesTheCurrentReplyOnce) {
  TransactionTracker t;
  const std::uint16_t id = t.begin(FunctionCode::kReadState);
  EXPECT_EQ(id, 1);
  EXPECT_TRUE(t.pending());
  EXPECT_EQ(t.match(reply(id, FunctionCode::kReadState)), ReplyMatch::kCurrent);
  EXPECT_FALSE(t.pending());
  // A duplicate of the same reply is now stale.
  EXPECT_EQ(t.match(reply(id, FunctionCode::kReadState)), ReplyMatch::kStale);
}

TEST(TransactionTracker, ExceptionIsAReply) {
  TransactionTracker t;
  const std::uint16_t id = t.begin(FunctionCode::kMoveBase);
  EXPECT_EQ(t.match(reply(id, FunctionCode::kMoveBase, MessageKind::kException)), ReplyMatch::kCurrent);
}

TEST(TransactionTracker, LateReplyToATimedOutRequestIsStale) {
  TransactionTracker t;
  const std::uint16_t first = t.begin(FunctionCode::kReadState);
  t.abandon();  // timed out
  const std::uint16_t second = t.begin(FunctionCode::kReadState);
  EXPECT_EQ(second, 2);
  // The late reply to the first request arrives first: it must not be taken for the second's.
  EXPECT_EQ(t.match(reply(first, FunctionCode::kReadState)), ReplyMatch::kStale);
  EXPECT_TRUE(t.pending());
  EXPECT_EQ(t.match(reply(second, FunctionCode::kReadState)), ReplyMatch::kCurrent);
  EXPECT_EQ(t.stale_count(), 1U);
}

TEST(TransactionTracker, UnknownIdsAndFunctions) {
  TransactionTracker t;
  const std::uint16_t id = t.begin(FunctionCode::kReadState);
  EXPECT_EQ(t.match(reply(500, FunctionCode::kReadState)), ReplyMatch::kUnknown);  // never issued
  EXPECT_EQ(t.match(reply(0, FunctionCode::kReadState)), ReplyMatch::kUnknown);
  EXPECT_EQ(t.match(reply(id, FunctionCode::kIdentify)), ReplyMatch::kUnknown);  // right id, wrong function
  EXPECT_TRUE(t.pending());
  EXPECT_EQ(t.unknown_count(), 3U);
  EXPECT_EQ(t.match(reply(id, FunctionCode::kReadState)), ReplyMatch::kCurrent);
}

TEST(TransactionTracker, EventsAndRequestsAreNotReplies) {
  TransactionTracker t;
  static_cast<void>(t.begin(FunctionCode::kReadState));
  EXPECT_EQ(t.match(reply(0, FunctionCode::kTelemetry, MessageKind::kEvent)), ReplyMatch::kNotReply);
  EXPECT_EQ(t.match(reply(1, FunctionCode::kReadState, MessageKind::kRequest)), ReplyMatch::kNotReply);
  EXPECT_TRUE(t.pending());
}

TEST(TransactionTracker, WrapsAroundSkippingZero) {
  TransactionTracker t;
  std::uint16_t id = 0;
  for (int i = 0; i < 65535; ++i) id = t.begin(FunctionCode::kHeartbeat);
  EXPECT_EQ(id, 65535);
  EXPECT_EQ(t.begin(FunctionCode::kHeartbeat), 1);  // not 0
  // 65535 was issued just before: stale, not unknown, across the wrap.
  EXPECT_EQ(t.match(reply(65535, FunctionCode::kHeartbeat)), ReplyMatch::kStale);
  EXPECT_EQ(t.match(reply(1, FunctionCode::kHeartbeat)), ReplyMatch::kCurrent);
}

TEST(TransactionTracker, OldIdsBeyondTheWindowAreUnknown) {
  TransactionTracker t;
  for (int i = 0; i < 3000; ++i) static_cast<void>(t.begin(FunctionCode::kHeartbeat));
  EXPECT_EQ(t.last_id(), 3000);
  EXPECT_EQ(t.match(reply(3000 - TransactionTracker::kStaleWindow + 1, FunctionCode::kHeartbeat)),
            ReplyMatch::kStale);
  EXPECT_EQ(t.match(reply(3000 - TransactionTracker::kStaleWindow, FunctionCode::kHeartbeat)),
            ReplyMatch::kUnknown);
}

}  // namespace
}  // namespace hbeam::protocol
