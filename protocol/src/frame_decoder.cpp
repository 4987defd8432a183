#include "hbeam/protocol/frame_decoder.hpp"

#include <algorithm>
#include <cstring>

namespace hbeam::protocol {

std::size_t FrameDecoder::feed(std::span<const std::uint8_t> data) noexcept {
  if (head_ > 0) {
    // Compact lazily, here rather than in next(), so a frame returned by next() stays valid.
    const std::size_t n = end_ - head_;
    if (n > 0) std::memmove(buf_.data(), buf_.data() + head_, n);
    head_ = 0;
    end_ = n;
  }
  const std::size_t take = std::min(data.size(), buf_.size() - end_);
  if (take > 0) std::memcpy(buf_.data() + end_, data.data(), take);
  end_ += take;
  return take;
}

DecodeResult FrameDecoder::next() noexcept {
  const DecodeResult r = decode_frame(std::span<const std::uint8_t>(buf_).subspan(head_, end_ - head_));
  head_ += r.consumed;
  if (r.status == DecodeStatus::kError) {
    ++errors_;
    skipped_ += r.consumed;
  }
  return r;
}

void FrameDecoder::reset() noexcept {
  head_ = 0;
  end_ = 0;
  errors_ = 0;
  skipped_ = 0;
}

}  // namespace hbeam::protocol
