#include "hbeam/station/request_dispatcher.hpp"

#include <gtest/gtest.h>

#include <array>
#include <optional>
#include <vector>

#include "hbeam/protocol/messages.hpp"

namespace hbeam::station {
namespace {

namespace p = hbeam::protocol;

// Drives a dispatcher with encoded frames, as the server does, and decodes its replies.
class DispatcherTest : public ::testing::Test {
 protected:
  DispatcherTest() : model_(StationConfig::defaults(p::StationRole::kGripper, 0)), dispatcher_(model_) {}

  // Sends raw frame bytes; returns the reply frame's header and payload copy, or nullopt if none.
  struct Reply {
    p::FrameHeader header;
    std::vector<std::uint8_t> payload;
  };
  std::optional<Reply> send_bytes(std::span<const std::uint8_t> bytes) {
    const p::DecodeResult in = p::decode_frame(bytes);
    EXPECT_EQ(in.status, p::DecodeStatus::kFrame);
    const std::size_t n = dispatcher_.handle(in.frame, out_);
    if (n == 0) return std::nullopt;
    const p::DecodeResult r = p::decode_frame(std::span<const std::uint8_t>(out_.data(), n));
    EXPECT_EQ(r.status, p::DecodeStatus::kFrame);
    EXPECT_EQ(r.consumed, n);
    return Reply{r.frame.header, {r.frame.payload.begin(), r.frame.payload.end()}};
  }

  template <class Request>
  std::optional<Reply> send(const Request& req, std::uint8_t station = 0) {
    std::array<std::uint8_t, p::kMaxFrameSize> buf{};
    const std::size_t n = p::encode_request(++txn_, station, req, buf);
    auto r = send_bytes(std::span<const std::uint8_t>(buf.data(), n));
    if (r) {
      EXPECT_EQ(r->header.transaction_id, txn_);  // echoed
      EXPECT_EQ(r->header.function, Request::kFunction);
      EXPECT_EQ(r->header.station_id, 0);  // always the station's own id
    }
    return r;
  }

  // Sends req and expects a response decoding as its Reply type.
  template <class Request>
  typename Request::Reply call(const Request& req) {
    const auto r = send(req);
    EXPECT_TRUE(r.has_value());
    if (!r) return {};
    EXPECT_EQ(r->header.kind, p::MessageKind::kResponse);
    const auto reply = Request::Reply::decode(r->payload);
    EXPECT_TRUE(reply.has_value());
    return reply.value_or(typename Request::Reply{});
  }

  // Sends req and returns the exception code (nullopt if the reply was not an exception).
  template <class Request>
  std::optional<p::ExceptionCode> refused(const Request& req, std::uint8_t station = 0) {
    const auto r = send(req, station);
    if (!r || r->header.kind != p::MessageKind::kException) return std::nullopt;
    const auto e = p::ExceptionPayload::decode(r->payload);
    if (!e) return std::nullopt;
    return e->code;
  }

  StationModel model_;
  RequestDispatcher dispatcher_;
  std::array<std::uint8_t, p::kMaxFrameSize> out_{};
  std::uint16_t txn_ = 0;
};

TEST_F(DispatcherTest, Identify) {
  const p::IdentifyReply id = call(p::IdentifyRequest{});
  EXPECT_EQ(id.role, p::StationRole::kGripper);
  EXPECT_EQ(id.station_id, 0);
  EXPECT_EQ(id.protocol_version, 1);
  EXPECT_EQ(id.track_min, 0.0);
  EXPECT_EQ(id.track_max, 8.0);
  EXPECT_EQ(id.vmax, 2.0);
}

TEST_F(DispatcherTest, LifecycleAndMotion) {
  EXPECT_EQ(refused(p::MoveBaseRequest{1.0, 2.0}), p::ExceptionCode::kWrongState);
  EXPECT_EQ(call(p::SetStateRequest{p::StationState::kSafe}).state, p::StationState::kSafe);
  EXPECT_EQ(call(p::SetStateRequest{p::StationState::kOperational}).state, p::StationState::kOperational);
  const p::MoveBaseReply mv = call(p::MoveBaseRequest{1.0, 9.0});
  EXPECT_EQ(mv.target_y, 1.0);
  EXPECT_EQ(mv.speed, 2.0);  // capped at vmax
  model_.step();
  model_.step();
  const p::StateReply s = call(p::ReadStateRequest{});
  EXPECT_EQ(s.state, p::StationState::kOperational);
  EXPECT_NEAR(s.base_y, 0.4, 1e-12);
  EXPECT_EQ(s.base_velocity, 2.0);
  EXPECT_EQ(s.target_y, 1.0);
  static_cast<void>(call(p::StopRequest{}));
  EXPECT_EQ(call(p::ReadStateRequest{}).target_y, s.base_y);
}

TEST_F(DispatcherTest, ProgramsAndTheirRefusals) {
  static_cast<void>(call(p::SetStateRequest{p::StationState::kSafe}));
  static_cast<void>(call(p::SetStateRequest{p::StationState::kOperational}));
  const p::RunProgramReply r = call(p::RunProgramRequest{p::ProgramKind::kGrip, 4});
  EXPECT_EQ(r.program, p::ProgramKind::kGrip);
  EXPECT_EQ(r.plate_id, 4U);
  EXPECT_EQ(r.total_steps, 10);
  EXPECT_EQ(refused(p::RunProgramRequest{p::ProgramKind::kWeld, 4}), p::ExceptionCode::kBadPayload);
  EXPECT_EQ(refused(p::MoveBaseRequest{9.0, 1.0}), p::ExceptionCode::kOutOfRange);
  // A move during the program is buffered behind it; then a second program is busy.
  static_cast<void>(call(p::MoveBaseRequest{1.0, 1.0}));
  EXPECT_EQ(refused(p::RunProgramRequest{p::ProgramKind::kGrip, 5}), p::ExceptionCode::kBusy);
  const p::StateReply s = call(p::ReadStateRequest{});
  EXPECT_EQ(s.program, p::ProgramKind::kGrip);
  EXPECT_EQ(s.plate_id, 4U);
  EXPECT_EQ(s.program_total, 10);
}

TEST_F(DispatcherTest, FaultRoundTrip) {
  EXPECT_EQ(call(p::InjectFaultRequest{p::FaultCode::kEmergencyStop}).state, p::StationState::kFault);
  const p::HeartbeatReply hb = call(p::HeartbeatRequest{});
  EXPECT_EQ(hb.state, p::StationState::kFault);
  EXPECT_EQ(hb.fault, p::FaultCode::kEmergencyStop);
  EXPECT_EQ(refused(p::MoveBaseRequest{1.0, 1.0}), p::ExceptionCode::kFaultActive);
  EXPECT_EQ(refused(p::SetStateRequest{p::StationState::kOperational}), p::ExceptionCode::kFaultActive);
  EXPECT_EQ(call(p::ResetFaultRequest{}).state, p::StationState::kSafe);
  EXPECT_EQ(refused(p::ResetFaultRequest{}), p::ExceptionCode::kWrongState);
}

TEST_F(DispatcherTest, UnknownFunctionBadPayloadWrongStation) {
  std::array<std::uint8_t, p::kMaxFrameSize> buf{};
  // Function 0x55 does not exist.
  std::size_t n =
      p::encode_frame(p::FrameHeader{p::MessageKind::kRequest, 5, 0, p::FunctionCode{0x55}, 0}, {}, buf);
  auto r = send_bytes(std::span<const std::uint8_t>(buf.data(), n));
  ASSERT_TRUE(r.has_value());
  EXPECT_EQ(r->header.kind, p::MessageKind::kException);
  EXPECT_EQ(r->header.function, p::FunctionCode{0x55});
  EXPECT_EQ(r->header.transaction_id, 5);
  EXPECT_EQ(p::ExceptionPayload::decode(r->payload)->code, p::ExceptionCode::kUnknownFunction);
  // Telemetry is an event, never a request.
  n = p::encode_frame(p::FrameHeader{p::MessageKind::kRequest, 6, 0, p::FunctionCode::kTelemetry, 0}, {},
                      buf);
  r = send_bytes(std::span<const std::uint8_t>(buf.data(), n));
  ASSERT_TRUE(r.has_value());
  EXPECT_EQ(p::ExceptionPayload::decode(r->payload)->code, p::ExceptionCode::kUnknownFunction);
  // A move base with 3 payload bytes instead of 16.
  const std::array<std::uint8_t, 3> junk{1, 2, 3};
  n = p::encode_frame(p::FrameHeader{p::MessageKind::kRequest, 7, 0, p::FunctionCode::kMoveBase, 0}, junk,
                      buf);
  r = send_bytes(std::span<const std::uint8_t>(buf.data(), n));
  ASSERT_TRUE(r.has_value());
  EXPECT_EQ(p::ExceptionPayload::decode(r->payload)->code, p::ExceptionCode::kBadPayload);
  // Addressed to station 3; this is station 0. kAnyStation is accepted.
  EXPECT_EQ(refused(p::ReadStateRequest{}, 3), p::ExceptionCode::kWrongStation);
  const auto any = send(p::IdentifyRequest{}, p::kAnyStation);
  ASSERT_TRUE(any.has_value());
  EXPECT_EQ(any->header.kind, p::MessageKind::kResponse);
}

TEST_F(DispatcherTest, NonRequestsAreIgnoredButFeedTheWatchdog) {
  static_cast<void>(call(p::SetStateRequest{p::StationState::kSafe}));
  static_cast<void>(call(p::SetStateRequest{p::StationState::kOperational}));
  std::array<std::uint8_t, p::kMaxFrameSize> buf{};
  const std::size_t n = p::encode_message(
      p::FrameHeader{p::MessageKind::kResponse, 9, 0, p::FunctionCode::kStop, 0}, p::Ack{}, buf);
  for (int i = 0; i < 10; ++i) {
    EXPECT_FALSE(send_bytes(std::span<const std::uint8_t>(buf.data(), n)).has_value());
    model_.step();
  }
  EXPECT_EQ(dispatcher_.ignored_frames(), 10U);
  EXPECT_EQ(model_.state(), p::StationState::kOperational);  // fed every step
  for (int i = 0; i < 3; ++i) model_.step();
  EXPECT_EQ(model_.state(), p::StationState::kSafe);  // and not when silent
}

TEST_F(DispatcherTest, TelemetrySubscription) {
  EXPECT_EQ(refused(p::SubscribeTelemetryRequest{101}), p::ExceptionCode::kOutOfRange);
  EXPECT_EQ(dispatcher_.telemetry_rate_hz(), 0);
  EXPECT_EQ(call(p::SubscribeTelemetryRequest{20}).rate_hz, 20);
  EXPECT_EQ(dispatcher_.telemetry_rate_hz(), 20);
  model_.step();
  std::array<std::uint8_t, p::kMaxFrameSize> buf{};
  for (std::uint32_t seq = 0; seq < 3; ++seq) {
    const std::size_t n = dispatcher_.encode_telemetry(buf);
    const p::DecodeResult r = p::decode_frame(std::span<const std::uint8_t>(buf.data(), n));
    ASSERT_EQ(r.status, p::DecodeStatus::kFrame);
    EXPECT_EQ(r.frame.header.kind, p::MessageKind::kEvent);
    EXPECT_EQ(r.frame.header.transaction_id, 0);
    const auto e = p::TelemetryEvent::decode(r.frame.payload);
    ASSERT_TRUE(e.has_value());
    EXPECT_EQ(e->sequence, seq);
    EXPECT_EQ(e->station_time_us, 100'000U);
    EXPECT_EQ(e->state, p::StationState::kInit);
  }
  EXPECT_EQ(call(p::SubscribeTelemetryRequest{0}).rate_hz, 0);
}

}  // namespace
}  // namespace hbeam::station
