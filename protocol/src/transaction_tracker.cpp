#include "hbeam/protocol/transaction_tracker.hpp"

namespace hbeam::protocol {

std::uint16_t TransactionTracker::begin(FunctionCode fn) noexcept {
  last_id_ = static_cast<std::uint16_t>(last_id_ + 1);
  if (last_id_ == 0) last_id_ = 1;  // 0 is the id of events
  if (issued_ < kStaleWindow) ++issued_;
  pending_ = true;
  function_ = fn;
  return last_id_;
}

ReplyMatch TransactionTracker::match(const FrameHeader& header) noexcept {
  if (header.kind != MessageKind::kResponse && header.kind != MessageKind::kException) {
    return ReplyMatch::kNotReply;
  }
  if (pending_ && header.transaction_id == last_id_) {
    if (header.function != function_) {
      ++unknown_;
      return ReplyMatch::kUnknown;
    }
    pending_ = false;
    return ReplyMatch::kCurrent;
  }
  // Distance back from the newest id, modulo 2^16; ids 0 is never issued.
  const auto back = static_cast<std::uint16_t>(last_id_ - header.transaction_id);
  if (header.transaction_id != 0 && back < issued_) {
    ++stale_;
    return ReplyMatch::kStale;
  }
  ++unknown_;
  return ReplyMatch::kUnknown;
}

}  // namespace hbeam::protocol
