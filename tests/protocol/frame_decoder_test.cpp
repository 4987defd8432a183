#include "hbeam/protocol/frame_decoder.hpp"

#include <gtest/gtest.h>

#include <array>
#include <cstdint>
#include <random>
#include <vector>

#include "hbeam/protocol/crc32c.hpp"
#include "hbeam/protocol/frame.hpp"
#include "hbeam/protocol/messages.hpp"

namespace hbeam::protocol {
namespace {

std::vector<std::uint8_t> frame_of(const auto& request, std::uint16_t txn = 1, std::uint8_t station = 0) {
  std::array<std::uint8_t, kMaxFrameSize> buf{};
  const std::size_t n = encode_request(txn, station, request, buf);
  return {buf.begin(), buf.begin() + static_cast<std::ptrdiff_t>(n)};
}

// Rewrites the CRC after a header edit, so that only the edited field is wrong.
void fix_crc(std::vector<std::uint8_t>& f) {
  const std::size_t body = f.size() - kCrcSize;
  const std::uint32_t c = crc32c(std::span<const std::uint8_t>(f).first(body));
  for (std::size_t i = 0; i < 4; ++i) f[body + i] = static_cast<std::uint8_t>(c >> (24 - 8 * i));
}

TEST(DecodeFrame, EmptyInputNeedsMore) {
  const DecodeResult r = decode_frame({});
  EXPECT_EQ(r.status, DecodeStatus::kNeedMore);
  EXPECT_EQ(r.consumed, 0U);
}

TEST(DecodeFrame, EveryTruncationNeedsMore) {
  const auto f = frame_of(MoveBaseRequest{5.0, 3.0});
  ASSERT_EQ(f.size(), 30U);
  for (std::size_t n = 0; n < f.size(); ++n) {
    const DecodeResult r = decode_frame(std::span<const std::uint8_t>(f).first(n));
    EXPECT_EQ(r.status, DecodeStatus::kNeedMore) << "prefix of " << n << " bytes";
    EXPECT_EQ(r.consumed, 0U);
  }
  const DecodeResult r = decode_frame(f);
  ASSERT_EQ(r.status, DecodeStatus::kFrame);
  EXPECT_EQ(r.consumed, 30U);
  EXPECT_EQ(r.frame.payload.size(), 16U);
  EXPECT_EQ(r.frame.bytes.size(), 30U);
}

TEST(DecodeFrame, TrailingBytesAreLeftForTheNextFrame) {
  auto f = frame_of(ReadStateRequest{});
  f.push_back(0x48);
  const DecodeResult r = decode_frame(f);
  ASSERT_EQ(r.status, DecodeStatus::kFrame);
  EXPECT_EQ(r.consumed, 14U);
}

TEST(DecodeFrame, BadMagic) {
  auto f = frame_of(ReadStateRequest{});
  f[1] = 0x43;
  const DecodeResult r = decode_frame(f);
  ASSERT_EQ(r.status, DecodeStatus::kError);
  EXPECT_EQ(r.error, DecodeError::kBadMagic);
  // 48 43 01 01 00 01 00 02 00 00 f2 1a 21 55 holds no other 0x48: all 14 bytes are dropped.
  EXPECT_EQ(r.consumed, 14U);
}

TEST(DecodeFrame, BadMagicIsReportedOnTheFirstByte) {
  const std::array<std::uint8_t, 1> one{0x00};
  const DecodeResult r = decode_frame(one);
  ASSERT_EQ(r.status, DecodeStatus::kError);
  EXPECT_EQ(r.error, DecodeError::kBadMagic);
  EXPECT_EQ(r.consumed, 1U);
}

TEST(DecodeFrame, WrongVersion) {
  auto f = frame_of(ReadStateRequest{});
  f[2] = 2;
  fix_crc(f);
  const DecodeResult r = decode_frame(f);
  ASSERT_EQ(r.status, DecodeStatus::kError);
  EXPECT_EQ(r.error, DecodeError::kBadVersion);
  // Reported as soon as the version byte is there.
  const DecodeResult early = decode_frame(std::span<const std::uint8_t>(f).first(3));
  EXPECT_EQ(early.status, DecodeStatus::kError);
  EXPECT_EQ(early.error, DecodeError::kBadVersion);
}

TEST(DecodeFrame, BadKind) {
  for (const int kind : {0, 5, 0xFF}) {
    auto f = frame_of(ReadStateRequest{});
    f[3] = static_cast<std::uint8_t>(kind);
    fix_crc(f);
    const DecodeResult r = decode_frame(f);
    ASSERT_EQ(r.status, DecodeStatus::kError) << kind;
    EXPECT_EQ(r.error, DecodeError::kBadKind);
  }
}

TEST(DecodeFrame, OversizedIsRejectedFromTheHeaderAlone) {
  // Length 1025 (0x0401): one more than kMaxPayloadSize. Only the 10 header bytes are given.
  const std::array<std::uint8_t, 10> header{0x48, 0x42, 0x01, 0x01, 0x00, 0x01, 0x00, 0x02, 0x04, 0x01};
  const DecodeResult r = decode_frame(header);
  ASSERT_EQ(r.status, DecodeStatus::kError);
  EXPECT_EQ(r.error, DecodeError::kOversized);
  EXPECT_EQ(r.consumed, 10U);  // no 0x48 after byte 0
  // Length 1024 is legal: it waits for the rest.
  auto ok = header;
  ok[8] = 0x04;
  ok[9] = 0x00;
  EXPECT_EQ(decode_frame(ok).status, DecodeStatus::kNeedMore);
}

TEST(DecodeFrame, MaximumPayloadRoundTrips) {
  std::vector<std::uint8_t> payload(kMaxPayloadSize, 0xA5);
  std::array<std::uint8_t, kMaxFrameSize> buf{};
  const std::size_t n =
      encode_frame(FrameHeader{MessageKind::kRequest, 9, 1, FunctionCode::kHeartbeat, 0}, payload, buf);
  ASSERT_EQ(n, kMaxFrameSize);
  const DecodeResult r = decode_frame(buf);
  ASSERT_EQ(r.status, DecodeStatus::kFrame);
  EXPECT_EQ(r.frame.payload.size(), kMaxPayloadSize);
  // One byte more does not encode.
  payload.push_back(0);
  std::array<std::uint8_t, kMaxFrameSize + 1> big{};
  EXPECT_EQ(encode_frame(FrameHeader{}, payload, big), 0U);
}

TEST(DecodeFrame, EncodeRefusesASmallBuffer) {
  std::array<std::uint8_t, 13> small{};
  EXPECT_EQ(encode_request(1, 0, ReadStateRequest{}, small), 0U);
  std::array<std::uint8_t, 14> exact{};
  EXPECT_EQ(encode_request(1, 0, ReadStateRequest{}, exact), 14U);
}

TEST(DecodeFrame, BadCrcOnAnyFlippedBit) {
  const auto good = frame_of(MoveBaseRequest{5.0, 3.0});
  // Flip every bit of the payload and of the CRC: each must be a CRC error.
  for (std::size_t i = kHeaderSize; i < good.size(); ++i) {
    for (int bit = 0; bit < 8; ++bit) {
      auto f = good;
      f[i] = static_cast<std::uint8_t>(f[i] ^ (1U << bit));
      const DecodeResult r = decode_frame(f);
      ASSERT_EQ(r.status, DecodeStatus::kError) << "byte " << i << " bit " << bit;
      EXPECT_EQ(r.error, DecodeError::kBadCrc);
      EXPECT_GE(r.consumed, 1U);
    }
  }
}

TEST(Resync, OffsetRule) {
  const std::array<std::uint8_t, 8> a{0x48, 0x00, 0x48, 0x41, 0x48, 0x42, 0x00, 0x00};
  EXPECT_EQ(resync_offset(a), 4U);  // 48 at 2 is followed by 41; 48 42 at 4
  const std::array<std::uint8_t, 3> b{0x00, 0x01, 0x48};
  EXPECT_EQ(resync_offset(b), 2U);  // a trailing 48 may start a frame
  const std::array<std::uint8_t, 3> c{0x48, 0x42, 0x00};
  EXPECT_EQ(resync_offset(c), 3U);  // byte 0 itself is never the answer
}

TEST(Resync, GarbageThenFrameIsFound) {
  // 48 00 at 2 is no candidate (48 must be followed by 42); 48 42 at 5 is, with a bad version (07).
  std::vector<std::uint8_t> stream{0x00, 0x11, 0x48, 0x00, 0x22, 0x48, 0x42, 0x07};
  const auto f = frame_of(HeartbeatRequest{}, 42);
  stream.insert(stream.end(), f.begin(), f.end());

  std::span<const std::uint8_t> rest(stream);
  std::vector<DecodeError> errors;
  std::vector<std::size_t> skipped;
  for (int guard = 0; guard < 16 && !rest.empty(); ++guard) {
    const DecodeResult r = decode_frame(rest);
    if (r.status == DecodeStatus::kFrame) {
      EXPECT_EQ(r.frame.header.transaction_id, 42);
      EXPECT_EQ(r.frame.header.function, FunctionCode::kHeartbeat);
      rest = rest.subspan(r.consumed);
      break;
    }
    ASSERT_EQ(r.status, DecodeStatus::kError);
    errors.push_back(r.error);
    skipped.push_back(r.consumed);
    rest = rest.subspan(r.consumed);
  }
  EXPECT_TRUE(rest.empty());
  EXPECT_EQ(errors, (std::vector<DecodeError>{DecodeError::kBadMagic, DecodeError::kBadVersion}));
  EXPECT_EQ(skipped, (std::vector<std::size_t>{5, 3}));  // to the 48 42 at 5, then to the frame at 8
}

TEST(Resync, FrameInsideACorruptFrameIsFound) {
  // A frame whose length field claims 30 bytes of payload, then a real frame inside those bytes.
  auto inner = frame_of(ReadStateRequest{}, 77);
  std::vector<std::uint8_t> stream{0x48, 0x42, 0x01, 0x01, 0x00, 0x05, 0x00, 0x02, 0x00, 0x1E};
  stream.insert(stream.end(), inner.begin(), inner.end());
  stream.resize(stream.size() + 30, 0x00);  // enough bytes for the bogus frame to be complete
  const DecodeResult first = decode_frame(stream);
  ASSERT_EQ(first.status, DecodeStatus::kError);
  EXPECT_EQ(first.error, DecodeError::kBadCrc);
  EXPECT_EQ(first.consumed, 10U);  // the inner frame's magic
  const DecodeResult second = decode_frame(std::span<const std::uint8_t>(stream).subspan(first.consumed));
  ASSERT_EQ(second.status, DecodeStatus::kFrame);
  EXPECT_EQ(second.frame.header.transaction_id, 77);
}

TEST(FrameDecoder, ByteByByte) {
  FrameDecoder d;
  std::vector<std::uint8_t> stream;
  for (std::uint16_t txn = 1; txn <= 3; ++txn) {
    const auto f = frame_of(MoveBaseRequest{1.0 * txn, 2.0}, txn);
    stream.insert(stream.end(), f.begin(), f.end());
  }
  std::vector<std::uint16_t> seen;
  for (const std::uint8_t b : stream) {
    ASSERT_EQ(d.feed(std::span<const std::uint8_t>(&b, 1)), 1U);
    for (;;) {
      const DecodeResult r = d.next();
      if (r.status == DecodeStatus::kNeedMore) break;
      ASSERT_EQ(r.status, DecodeStatus::kFrame);
      seen.push_back(r.frame.header.transaction_id);
      const auto m = MoveBaseRequest::decode(r.frame.payload);
      ASSERT_TRUE(m.has_value());
      EXPECT_EQ(m->target_y, 1.0 * r.frame.header.transaction_id);
    }
  }
  EXPECT_EQ(seen, (std::vector<std::uint16_t>{1, 2, 3}));
  EXPECT_EQ(d.buffered(), 0U);
  EXPECT_EQ(d.error_count(), 0U);
}

TEST(FrameDecoder, RandomGarbageNeverStallsAndValidFramesSurvive) {
  std::mt19937 rng(1234);
  std::uniform_int_distribution<int> byte(0, 255);
  std::vector<std::uint8_t> stream;
  for (int i = 0; i < 64 * 1024; ++i) stream.push_back(static_cast<std::uint8_t>(byte(rng)));
  const auto f = frame_of(IdentifyRequest{}, 999);
  stream.insert(stream.end(), f.begin(), f.end());

  FrameDecoder d;
  std::span<const std::uint8_t> rest(stream);
  std::size_t frames = 0;
  std::uint16_t last_txn = 0;
  std::size_t iterations = 0;
  while (!rest.empty()) {
    ASSERT_LT(++iterations, stream.size() + 10) << "no progress";
    rest = rest.subspan(d.feed(rest.first(std::min<std::size_t>(rest.size(), 1500))));
    for (;;) {
      const DecodeResult r = d.next();
      if (r.status == DecodeStatus::kNeedMore) break;
      if (r.status == DecodeStatus::kFrame) {
        ++frames;
        last_txn = r.frame.header.transaction_id;
      }
    }
  }
  EXPECT_GT(d.error_count(), 0U);
  // The frame at the end is found (random bytes before it could at most leave a false start pending,
  // which the frame's own magic resolves).
  EXPECT_EQ(frames, 1U);
  EXPECT_EQ(last_txn, 999);
}

TEST(FrameDecoder, FullBufferAlwaysMakesProgress) {
  // A header that claims the maximum payload, followed by junk: the buffer fills, then the CRC fails.
  FrameDecoder d;
  std::vector<std::uint8_t> stream{0x48, 0x42, 0x01, 0x01, 0x00, 0x01, 0x00, 0x02, 0x04, 0x00};
  stream.resize(kMaxFrameSize + 100, 0x00);
  std::span<const std::uint8_t> rest(stream);
  rest = rest.subspan(d.feed(rest));
  EXPECT_EQ(d.buffered(), kMaxFrameSize);
  const DecodeResult r = d.next();
  ASSERT_EQ(r.status, DecodeStatus::kError);
  EXPECT_EQ(r.error, DecodeError::kBadCrc);
  EXPECT_EQ(r.consumed, kMaxFrameSize);  // no magic anywhere after byte 0
  EXPECT_EQ(d.feed(rest), 100U);
}

}  // namespace
}  // namespace hbeam::protocol
