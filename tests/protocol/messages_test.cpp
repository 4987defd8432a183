#include "hbeam/protocol/messages.hpp"

#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

#include "hbeam/protocol/frame.hpp"

namespace hbeam::protocol {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

// Encodes m as a frame of the given kind and function, decodes the frame and the payload, and
// checks both the header and the payload survive unchanged.
template <class M>
void round_trip(const M& m, MessageKind kind, FunctionCode fn) {
  std::array<std::uint8_t, kMaxFrameSize> buf{};
  const FrameHeader h{kind, 0x1234, 3, fn, 0};
  const std::size_t n = encode_message(h, m, buf);
  ASSERT_EQ(n, kHeaderSize + M::kWireSize + kCrcSize);
  const DecodeResult r = decode_frame(std::span<const std::uint8_t>(buf.data(), n));
  ASSERT_EQ(r.status, DecodeStatus::kFrame);
  EXPECT_EQ(r.frame.header.kind, kind);
  EXPECT_EQ(r.frame.header.transaction_id, 0x1234);
  EXPECT_EQ(r.frame.header.station_id, 3);
  EXPECT_EQ(r.frame.header.function, fn);
  EXPECT_EQ(r.frame.header.payload_length, M::kWireSize);
  const std::optional<M> back = M::decode(r.frame.payload);
  ASSERT_TRUE(back.has_value());
  EXPECT_EQ(*back, m);
  // Any other length is refused.
  std::vector<std::uint8_t> longer(r.frame.payload.begin(), r.frame.payload.end());
  longer.push_back(0);
  EXPECT_FALSE(M::decode(longer).has_value());
  if constexpr (M::kWireSize > 0) {
    EXPECT_FALSE(M::decode(r.frame.payload.first(M::kWireSize - 1)).has_value());
  }
}

template <class M>
std::vector<std::uint8_t> payload_of(const M& m) {
  std::vector<std::uint8_t> p(M::kWireSize);
  ByteWriter w(p);
  m.encode(w);
  EXPECT_FALSE(w.overflow());
  EXPECT_EQ(w.size(), M::kWireSize);
  return p;
}

TEST(RoundTrip, EmptyRequests) {
  round_trip(IdentifyRequest{}, MessageKind::kRequest, FunctionCode::kIdentify);
  round_trip(ReadStateRequest{}, MessageKind::kRequest, FunctionCode::kReadState);
  round_trip(StopRequest{}, MessageKind::kRequest, FunctionCode::kStop);
  round_trip(ResetFaultRequest{}, MessageKind::kRequest, FunctionCode::kResetFault);
  round_trip(HeartbeatRequest{}, MessageKind::kRequest, FunctionCode::kHeartbeat);
  round_trip(Ack{}, MessageKind::kResponse, FunctionCode::kStop);
}

TEST(RoundTrip, Identify) {
  round_trip(IdentifyReply{StationRole::kWelder, 2, kProtocolVersion, 1.0, 8.0, 3.0, 8.0},
             MessageKind::kResponse, FunctionCode::kIdentify);
}

TEST(RoundTrip, State) {
  StateReply s;
  s.state = StationState::kFault;
  s.fault = FaultCode::kEmergencyStop;
  s.program = ProgramKind::kWeld;
  s.plate_id = 0xDEADBEEF;
  s.program_step = 7;
  s.program_total = 20;
  s.station_time_us = 0x0102030405060708ULL;
  s.base_y = 6.4;
  s.base_velocity = -3.0;
  s.target_y = -0.0;  // the sign of zero survives: bit patterns, not values
  s.joints = {0.1, -0.2, 0.3, -0.4, 0.5, -0.6};
  round_trip(s, MessageKind::kResponse, FunctionCode::kReadState);
  const auto back = StateReply::decode(payload_of(s));
  ASSERT_TRUE(back.has_value());
  EXPECT_TRUE(std::signbit(back->target_y));
}

TEST(RoundTrip, Commands) {
  round_trip(MoveBaseRequest{7.0, 10.0}, MessageKind::kRequest, FunctionCode::kMoveBase);
  round_trip(MoveBaseReply{7.0, 3.0}, MessageKind::kResponse, FunctionCode::kMoveBase);
  round_trip(RunProgramRequest{ProgramKind::kRivet, 12}, MessageKind::kRequest, FunctionCode::kRunProgram);
  round_trip(RunProgramReply{ProgramKind::kRivet, 12, 20}, MessageKind::kResponse, FunctionCode::kRunProgram);
  round_trip(SetStateRequest{StationState::kOperational}, MessageKind::kRequest, FunctionCode::kSetState);
  round_trip(TransitionReply{StationState::kSafe}, MessageKind::kResponse, FunctionCode::kSetState);
  round_trip(SubscribeTelemetryRequest{50}, MessageKind::kRequest, FunctionCode::kSubscribeTelemetry);
  round_trip(SubscribeTelemetryReply{50}, MessageKind::kResponse, FunctionCode::kSubscribeTelemetry);
  round_trip(HeartbeatReply{StationState::kOperational, FaultCode::kNone}, MessageKind::kResponse,
             FunctionCode::kHeartbeat);
  round_trip(InjectFaultRequest{FaultCode::kArm}, MessageKind::kRequest, FunctionCode::kInjectFault);
  round_trip(ExceptionPayload{ExceptionCode::kFaultActive}, MessageKind::kException, FunctionCode::kMoveBase);
}

TEST(RoundTrip, Telemetry) {
  TelemetryEvent e;
  e.sequence = 0xFFFFFFFF;
  e.station_time_us = 123456789;
  e.state = StationState::kSafe;
  e.base_y = 3.3;
  e.joints = {2.9, -2.0, 2.6, -3.3, 2.0, -6.2};
  round_trip(e, MessageKind::kEvent, FunctionCode::kTelemetry);
}

TEST(Validation, NonFiniteFloatsAreRefused) {
  EXPECT_FALSE(MoveBaseRequest::decode(payload_of(MoveBaseRequest{kNaN, 1.0})).has_value());
  EXPECT_FALSE(MoveBaseRequest::decode(payload_of(MoveBaseRequest{1.0, kInf})).has_value());
  StateReply s;
  s.joints[5] = kNaN;
  EXPECT_FALSE(StateReply::decode(payload_of(s)).has_value());
  TelemetryEvent e;
  e.base_y = -kInf;
  EXPECT_FALSE(TelemetryEvent::decode(payload_of(e)).has_value());
}

TEST(Validation, EnumsAreChecked) {
  EXPECT_FALSE(RunProgramRequest::decode(std::vector<std::uint8_t>{0, 0, 0, 0, 1}).has_value());  // kNone
  EXPECT_FALSE(RunProgramRequest::decode(std::vector<std::uint8_t>{4, 0, 0, 0, 1}).has_value());
  EXPECT_TRUE(RunProgramRequest::decode(std::vector<std::uint8_t>{3, 0, 0, 0, 1}).has_value());
  EXPECT_FALSE(SetStateRequest::decode(std::vector<std::uint8_t>{4}).has_value());
  EXPECT_FALSE(InjectFaultRequest::decode(std::vector<std::uint8_t>{0}).has_value());
  EXPECT_FALSE(InjectFaultRequest::decode(std::vector<std::uint8_t>{4}).has_value());
  EXPECT_FALSE(ExceptionPayload::decode(std::vector<std::uint8_t>{0}).has_value());
  EXPECT_FALSE(ExceptionPayload::decode(std::vector<std::uint8_t>{8}).has_value());
  EXPECT_TRUE(ExceptionPayload::decode(std::vector<std::uint8_t>{7}).has_value());
  auto id = payload_of(IdentifyReply{StationRole::kGripper, 0, 1, 0.0, 8.0, 2.0, 0.0});
  id[0] = 3;
  EXPECT_FALSE(IdentifyReply::decode(id).has_value());
}

TEST(Validation, ConsistencyRules) {
  // FAULT without a fault code, and a fault code outside FAULT.
  EXPECT_FALSE(HeartbeatReply::decode(std::vector<std::uint8_t>{3, 0}).has_value());
  EXPECT_FALSE(HeartbeatReply::decode(std::vector<std::uint8_t>{2, 1}).has_value());
  EXPECT_TRUE(HeartbeatReply::decode(std::vector<std::uint8_t>{3, 1}).has_value());
  StateReply s;
  s.program = ProgramKind::kGrip;
  s.program_step = 11;
  s.program_total = 10;
  EXPECT_FALSE(StateReply::decode(payload_of(s)).has_value());
  // Identify: empty track, non-positive vmax, home outside the track.
  EXPECT_FALSE(
      IdentifyReply::decode(payload_of(IdentifyReply{StationRole::kGripper, 0, 1, 8.0, 8.0, 2.0, 8.0})));
  EXPECT_FALSE(
      IdentifyReply::decode(payload_of(IdentifyReply{StationRole::kGripper, 0, 1, 0.0, 8.0, 0.0, 0.0})));
  EXPECT_FALSE(
      IdentifyReply::decode(payload_of(IdentifyReply{StationRole::kGripper, 0, 1, 0.0, 7.0, 3.0, 8.0})));
}

TEST(ByteIo, BigEndianLayout) {
  std::array<std::uint8_t, 15> b{};
  ByteWriter w(b);
  w.put_u8(0x01);
  w.put_u16(0x0203);
  w.put_u32(0x04050607);
  w.put_f64(1.0);  // 0x3FF0000000000000
  EXPECT_FALSE(w.overflow());
  EXPECT_EQ(b, (std::array<std::uint8_t, 15>{1, 2, 3, 4, 5, 6, 7, 0x3F, 0xF0, 0, 0, 0, 0, 0, 0}));
  w.put_u8(0);
  EXPECT_TRUE(w.overflow());
  ByteReader r(b);
  EXPECT_EQ(r.get_u8(), 0x01);
  EXPECT_EQ(r.get_u16(), 0x0203);
  EXPECT_EQ(r.get_u32(), 0x04050607U);
  EXPECT_EQ(r.get_f64(), 1.0);
  EXPECT_FALSE(r.underflow());
  EXPECT_EQ(r.get_u8(), 0);
  EXPECT_TRUE(r.underflow());
}

}  // namespace
}  // namespace hbeam::protocol
