// Golden frames: the exact bytes of protocol/README.md's worked example and golden frames. Each
// vector is encoded and decoded here, and must also appear verbatim in the README (read at run time),
// so that the spec and the code cannot drift apart.

#include <gtest/gtest.h>

#include <array>
#include <cctype>
#include <cstdint>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "hbeam/protocol/frame.hpp"
#include "hbeam/protocol/messages.hpp"
#include "hex_bytes.hpp"

namespace hbeam::protocol {
namespace {

using golden::hex;
using golden::to_hex;

// Every run of hex bytes in the README (golden::hex_runs).
std::vector<std::string> readme_hex_runs() { return golden::hex_runs(golden::read_text(HBEAM_PROTOCOL_README)); }

bool in_readme(std::span<const std::uint8_t> frame) {
  const std::string want = to_hex(frame);
  for (const std::string& run : readme_hex_runs()) {
    if (run == want) return true;
  }
  return false;
}

TEST(Golden, ReadmeIsReadable) {
  EXPECT_GE(readme_hex_runs().size(), 5U) << HBEAM_PROTOCOL_README;
}

TEST(Golden, ReadStateRequest) {
  const auto golden = hex("48 42 01 01 00 01 00 02 00 00 f2 1a 21 55");
  std::array<std::uint8_t, kMaxFrameSize> buf{};
  const std::size_t n = encode_request(1, 0, ReadStateRequest{}, buf);
  ASSERT_EQ(n, golden.size());
  EXPECT_EQ(std::vector<std::uint8_t>(buf.begin(), buf.begin() + static_cast<std::ptrdiff_t>(n)), golden);
  EXPECT_TRUE(in_readme(golden));

  const DecodeResult r = decode_frame(golden);
  ASSERT_EQ(r.status, DecodeStatus::kFrame);
  EXPECT_EQ(r.consumed, 14U);
  EXPECT_EQ(r.frame.header, (FrameHeader{MessageKind::kRequest, 1, 0, FunctionCode::kReadState, 0}));
  EXPECT_TRUE(ReadStateRequest::decode(r.frame.payload).has_value());
}

TEST(Golden, ReadStateReply) {
  const auto golden =
      hex("48 42 01 02 00 01 00 02 00 5b 02 00 00 00 00 00"
          " 00 00 00 00 00 00 00 00 00 00 16 e3 60 40 04 00"
          " 00 00 00 00 00 40 00 00 00 00 00 00 00 40 10 00"
          " 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00"
          " 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00"
          " 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00"
          " 00 00 00 00 00 d2 cb 6b 9e");
  StateReply s;
  s.state = StationState::kOperational;
  s.station_time_us = 1'500'000;
  s.base_y = 2.5;
  s.base_velocity = 2.0;
  s.target_y = 4.0;
  std::array<std::uint8_t, kMaxFrameSize> buf{};
  const FrameHeader request{MessageKind::kRequest, 1, 0, FunctionCode::kReadState, 0};
  const std::size_t n = encode_response(request, 0, s, buf);
  ASSERT_EQ(n, 105U);
  ASSERT_EQ(n, golden.size());
  EXPECT_EQ(std::vector<std::uint8_t>(buf.begin(), buf.begin() + 105), golden);
  EXPECT_TRUE(in_readme(golden));

  const DecodeResult r = decode_frame(golden);
  ASSERT_EQ(r.status, DecodeStatus::kFrame);
  EXPECT_EQ(r.frame.header.kind, MessageKind::kResponse);
  EXPECT_EQ(r.frame.header.payload_length, 91);
  const auto decoded = StateReply::decode(r.frame.payload);
  ASSERT_TRUE(decoded.has_value());
  EXPECT_EQ(*decoded, s);
}

TEST(Golden, ExceptionWrongState) {
  const auto golden = hex("48 42 01 03 00 02 00 03 00 01 05 6b 89 90 f8");
  std::array<std::uint8_t, kMaxFrameSize> buf{};
  const std::size_t n = encode_exception(FrameHeader{MessageKind::kRequest, 2, 0, FunctionCode::kMoveBase, 0},
                                         0, ExceptionCode::kWrongState, buf);
  ASSERT_EQ(n, golden.size());
  EXPECT_EQ(std::vector<std::uint8_t>(buf.begin(), buf.begin() + static_cast<std::ptrdiff_t>(n)), golden);
  EXPECT_TRUE(in_readme(golden));
}

TEST(Golden, MoveBaseRequest) {
  const auto golden =
      hex("48 42 01 01 00 03 02 03 00 10 40 14 00 00 00 00 00 00 40 08 00 00 00 00 00 00 65 a4 9c 1d");
  std::array<std::uint8_t, kMaxFrameSize> buf{};
  const std::size_t n = encode_request(3, 2, MoveBaseRequest{5.0, 3.0}, buf);
  ASSERT_EQ(n, golden.size());
  EXPECT_EQ(std::vector<std::uint8_t>(buf.begin(), buf.begin() + static_cast<std::ptrdiff_t>(n)), golden);
  EXPECT_TRUE(in_readme(golden));
}

TEST(Golden, TelemetryEvent) {
  const auto golden =
      hex("48 42 01 04 00 00 01 0a 00 45 00 00 00 07 00 00"
          " 00 00 00 03 0d 40 02 3f f0 00 00 00 00 00 00 3f"
          " e0 00 00 00 00 00 00 bf d0 00 00 00 00 00 00 00"
          " 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00"
          " 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 52"
          " c4 02 aa");
  TelemetryEvent e;
  e.sequence = 7;
  e.station_time_us = 200'000;
  e.state = StationState::kOperational;
  e.base_y = 1.0;
  e.joints = {0.5, -0.25, 0.0, 0.0, 0.0, 0.0};
  std::array<std::uint8_t, kMaxFrameSize> buf{};
  const std::size_t n =
      encode_message(FrameHeader{MessageKind::kEvent, 0, 1, FunctionCode::kTelemetry, 0}, e, buf);
  ASSERT_EQ(n, golden.size());
  EXPECT_EQ(std::vector<std::uint8_t>(buf.begin(), buf.begin() + static_cast<std::ptrdiff_t>(n)), golden);
  EXPECT_TRUE(in_readme(golden));
  const DecodeResult r = decode_frame(golden);
  ASSERT_EQ(r.status, DecodeStatus::kFrame);
  const auto decoded = TelemetryEvent::decode(r.frame.payload);
  ASSERT_TRUE(decoded.has_value());
  EXPECT_EQ(*decoded, e);
}

}  // namespace
}  // namespace hbeam::protocol
