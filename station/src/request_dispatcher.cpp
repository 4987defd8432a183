#include "hbeam/station/request_dispatcher.hpp"

#include <optional>

#include "hbeam/protocol/messages.hpp"

namespace hbeam::station {

namespace p = hbeam::protocol;

namespace {

p::ExceptionCode to_exception(const std::error_code& ec) noexcept {
  if (ec.category() == p::exception_category()) return static_cast<p::ExceptionCode>(ec.value());
  return p::ExceptionCode::kBadPayload;  // not reached: the model only returns exception codes
}

}  // namespace

// Decodes the request payload (kBadPayload if invalid), runs fn(request, reply) -> error_code, and
// encodes the reply or the exception.
template <class Request, class Fn>
std::size_t RequestDispatcher::serve(const p::Frame& frame, std::span<std::uint8_t> out, Fn&& fn) noexcept {
  const std::uint8_t id = model_.config().id;
  const std::optional<Request> req = Request::decode(frame.payload);
  if (!req) return p::encode_exception(frame.header, id, p::ExceptionCode::kBadPayload, out);
  typename Request::Reply reply{};
  if (const std::error_code ec = fn(*req, reply)) {
    return p::encode_exception(frame.header, id, to_exception(ec), out);
  }
  return p::encode_response(frame.header, id, reply, out);
}

std::size_t RequestDispatcher::handle(const p::Frame& frame, std::span<std::uint8_t> out) noexcept {
  model_.feed_watchdog();
  const p::FrameHeader& h = frame.header;
  if (h.kind != p::MessageKind::kRequest) {
    ++ignored_;
    return 0;
  }
  const std::uint8_t id = model_.config().id;
  if (h.station_id != id && h.station_id != p::kAnyStation) {
    return p::encode_exception(h, id, p::ExceptionCode::kWrongStation, out);
  }
  StationModel& m = model_;
  switch (h.function) {
    case p::FunctionCode::kIdentify:
      return serve<p::IdentifyRequest>(frame, out, [&](const auto&, p::IdentifyReply& r) {
        r = m.identity();
        return std::error_code{};
      });
    case p::FunctionCode::kReadState:
      return serve<p::ReadStateRequest>(frame, out, [&](const auto&, p::StateReply& r) {
        r = m.state_reply();
        return std::error_code{};
      });
    case p::FunctionCode::kMoveBase:
      return serve<p::MoveBaseRequest>(frame, out, [&](const p::MoveBaseRequest& q, p::MoveBaseReply& r) {
        const std::error_code ec = m.move_base(q.target_y, q.speed);
        r = p::MoveBaseReply{m.target_y(), m.commanded_speed()};
        return ec;
      });
    case p::FunctionCode::kStop:
      return serve<p::StopRequest>(frame, out, [&](const auto&, p::Ack&) { return m.stop(); });
    case p::FunctionCode::kRunProgram:
      return serve<p::RunProgramRequest>(
          frame, out, [&](const p::RunProgramRequest& q, p::RunProgramReply& r) {
            const std::error_code ec = m.run_program(q.program, q.plate_id);
            r = p::RunProgramReply{q.program, q.plate_id, m.program_steps(q.program)};
            return ec;
          });
    case p::FunctionCode::kSetState:
      return serve<p::SetStateRequest>(frame, out, [&](const p::SetStateRequest& q, p::TransitionReply& r) {
        const std::error_code ec = m.request_state(q.target);
        r.state = m.state();
        return ec;
      });
    case p::FunctionCode::kSubscribeTelemetry:
      return serve<p::SubscribeTelemetryRequest>(
          frame, out, [&](const p::SubscribeTelemetryRequest& q, p::SubscribeTelemetryReply& r) {
            if (q.rate_hz > kMaxTelemetryHz) return std::error_code(p::ExceptionCode::kOutOfRange);
            if (q.rate_hz != telemetry_rate_hz_) telemetry_sequence_ = 0;
            telemetry_rate_hz_ = q.rate_hz;
            r.rate_hz = q.rate_hz;
            return std::error_code{};
          });
    case p::FunctionCode::kResetFault:
      return serve<p::ResetFaultRequest>(frame, out, [&](const auto&, p::TransitionReply& r) {
        const std::error_code ec = m.reset_fault();
        r.state = m.state();
        return ec;
      });
    case p::FunctionCode::kHeartbeat:
      return serve<p::HeartbeatRequest>(frame, out, [&](const auto&, p::HeartbeatReply& r) {
        r = p::HeartbeatReply{m.state(), m.fault()};
        return std::error_code{};
      });
    case p::FunctionCode::kInjectFault:
      return serve<p::InjectFaultRequest>(frame, out,
                                          [&](const p::InjectFaultRequest& q, p::TransitionReply& r) {
                                            m.inject_fault(q.fault);
                                            r.state = m.state();
                                            return std::error_code{};
                                          });
    case p::FunctionCode::kTelemetry:  // an event, never a request
      break;
  }
  return p::encode_exception(h, id, p::ExceptionCode::kUnknownFunction, out);
}

std::size_t RequestDispatcher::encode_telemetry(std::span<std::uint8_t> out) noexcept {
  p::TelemetryEvent e = model_.telemetry();
  e.sequence = telemetry_sequence_++;
  return p::encode_message(
      p::FrameHeader{p::MessageKind::kEvent, 0, model_.config().id, p::FunctionCode::kTelemetry, 0}, e, out);
}

}  // namespace hbeam::station
