#include "hbeam/protocol/messages.hpp"

#include <cmath>

namespace hbeam::protocol {
namespace {

bool finite(double v) noexcept {
  return std::isfinite(v);
}

template <class T>
std::optional<T> decode_empty(std::span<const std::uint8_t> p) noexcept {
  if (!p.empty()) return std::nullopt;
  return T{};
}

// Joints are written in order, base joint first.
void put_joints(ByteWriter& w, const JointArray& joints) noexcept {
  for (const double q : joints) w.put_f64(q);
}

bool get_joints(ByteReader& r, JointArray& joints) noexcept {
  for (double& q : joints) {
    q = r.get_f64();
    if (!finite(q)) return false;
  }
  return true;
}

bool fault_consistent(StationState s, FaultCode f) noexcept {
  return (s == StationState::kFault) == (f != FaultCode::kNone);
}

}  // namespace

std::optional<Ack> Ack::decode(std::span<const std::uint8_t> p) noexcept {
  return decode_empty<Ack>(p);
}
std::optional<IdentifyRequest> IdentifyRequest::decode(std::span<const std::uint8_t> p) noexcept {
  return decode_empty<IdentifyRequest>(p);
}
std::optional<ReadStateRequest> ReadStateRequest::decode(std::span<const std::uint8_t> p) noexcept {
  return decode_empty<ReadStateRequest>(p);
}
std::optional<StopRequest> StopRequest::decode(std::span<const std::uint8_t> p) noexcept {
  return decode_empty<StopRequest>(p);
}
std::optional<ResetFaultRequest> ResetFaultRequest::decode(std::span<const std::uint8_t> p) noexcept {
  return decode_empty<ResetFaultRequest>(p);
}
std::optional<HeartbeatRequest> HeartbeatRequest::decode(std::span<const std::uint8_t> p) noexcept {
  return decode_empty<HeartbeatRequest>(p);
}

void IdentifyReply::encode(ByteWriter& w) const noexcept {
  w.put_u8(static_cast<std::uint8_t>(role));
  w.put_u8(station_id);
  w.put_u8(protocol_version);
  w.put_f64(track_min);
  w.put_f64(track_max);
  w.put_f64(vmax);
  w.put_f64(home_y);
}

std::optional<IdentifyReply> IdentifyReply::decode(std::span<const std::uint8_t> p) noexcept {
  if (p.size() != kWireSize) return std::nullopt;
  ByteReader r(p);
  const std::uint8_t role = r.get_u8();
  if (!is_valid_station_role(role)) return std::nullopt;
  IdentifyReply m;
  m.role = static_cast<StationRole>(role);
  m.station_id = r.get_u8();
  m.protocol_version = r.get_u8();
  m.track_min = r.get_f64();
  m.track_max = r.get_f64();
  m.vmax = r.get_f64();
  m.home_y = r.get_f64();
  if (!finite(m.track_min) || !finite(m.track_max) || !finite(m.vmax) || !finite(m.home_y))
    return std::nullopt;
  if (!(m.track_min < m.track_max) || !(m.vmax > 0.0)) return std::nullopt;
  if (m.home_y < m.track_min || m.home_y > m.track_max) return std::nullopt;
  return m;
}

void StateReply::encode(ByteWriter& w) const noexcept {
  w.put_u8(static_cast<std::uint8_t>(state));
  w.put_u8(static_cast<std::uint8_t>(fault));
  w.put_u8(static_cast<std::uint8_t>(program));
  w.put_u32(plate_id);
  w.put_u16(program_step);
  w.put_u16(program_total);
  w.put_u64(station_time_us);
  w.put_f64(base_y);
  w.put_f64(base_velocity);
  w.put_f64(target_y);
  put_joints(w, joints);
}

std::optional<StateReply> StateReply::decode(std::span<const std::uint8_t> p) noexcept {
  if (p.size() != kWireSize) return std::nullopt;
  ByteReader r(p);
  const std::uint8_t state = r.get_u8();
  const std::uint8_t fault = r.get_u8();
  const std::uint8_t program = r.get_u8();
  if (!is_valid_station_state(state) || !is_valid_fault_code(fault) || !is_valid_program_kind(program)) {
    return std::nullopt;
  }
  StateReply m;
  m.state = static_cast<StationState>(state);
  m.fault = static_cast<FaultCode>(fault);
  m.program = static_cast<ProgramKind>(program);
  if (!fault_consistent(m.state, m.fault)) return std::nullopt;
  m.plate_id = r.get_u32();
  m.program_step = r.get_u16();
  m.program_total = r.get_u16();
  if (m.program_step > m.program_total) return std::nullopt;
  m.station_time_us = r.get_u64();
  m.base_y = r.get_f64();
  m.base_velocity = r.get_f64();
  m.target_y = r.get_f64();
  if (!finite(m.base_y) || !finite(m.base_velocity) || !finite(m.target_y)) return std::nullopt;
  if (!get_joints(r, m.joints)) return std::nullopt;
  return m;
}

void MoveBaseRequest::encode(ByteWriter& w) const noexcept {
  w.put_f64(target_y);
  w.put_f64(speed);
}

std::optional<MoveBaseRequest> MoveBaseRequest::decode(std::span<const std::uint8_t> p) noexcept {
  if (p.size() != kWireSize) return std::nullopt;
  ByteReader r(p);
  MoveBaseRequest m;
  m.target_y = r.get_f64();
  m.speed = r.get_f64();
  if (!finite(m.target_y) || !finite(m.speed)) return std::nullopt;
  return m;
}

void MoveBaseReply::encode(ByteWriter& w) const noexcept {
  w.put_f64(target_y);
  w.put_f64(speed);
}

std::optional<MoveBaseReply> MoveBaseReply::decode(std::span<const std::uint8_t> p) noexcept {
  if (p.size() != kWireSize) return std::nullopt;
  ByteReader r(p);
  MoveBaseReply m;
  m.target_y = r.get_f64();
  m.speed = r.get_f64();
  if (!finite(m.target_y) || !finite(m.speed)) return std::nullopt;
  return m;
}

void RunProgramRequest::encode(ByteWriter& w) const noexcept {
  w.put_u8(static_cast<std::uint8_t>(program));
  w.put_u32(plate_id);
}

std::optional<RunProgramRequest> RunProgramRequest::decode(std::span<const std::uint8_t> p) noexcept {
  if (p.size() != kWireSize) return std::nullopt;
  ByteReader r(p);
  const std::uint8_t program = r.get_u8();
  if (!is_valid_program_kind(program) || program == 0) return std::nullopt;
  RunProgramRequest m;
  m.program = static_cast<ProgramKind>(program);
  m.plate_id = r.get_u32();
  return m;
}

void RunProgramReply::encode(ByteWriter& w) const noexcept {
  w.put_u8(static_cast<std::uint8_t>(program));
  w.put_u32(plate_id);
  w.put_u16(total_steps);
}

std::optional<RunProgramReply> RunProgramReply::decode(std::span<const std::uint8_t> p) noexcept {
  if (p.size() != kWireSize) return std::nullopt;
  ByteReader r(p);
  const std::uint8_t program = r.get_u8();
  if (!is_valid_program_kind(program) || program == 0) return std::nullopt;
  RunProgramReply m;
  m.program = static_cast<ProgramKind>(program);
  m.plate_id = r.get_u32();
  m.total_steps = r.get_u16();
  return m;
}

void TransitionReply::encode(ByteWriter& w) const noexcept {
  w.put_u8(static_cast<std::uint8_t>(state));
}

std::optional<TransitionReply> TransitionReply::decode(std::span<const std::uint8_t> p) noexcept {
  if (p.size() != kWireSize || !is_valid_station_state(p[0])) return std::nullopt;
  return TransitionReply{static_cast<StationState>(p[0])};
}

void SetStateRequest::encode(ByteWriter& w) const noexcept {
  w.put_u8(static_cast<std::uint8_t>(target));
}

std::optional<SetStateRequest> SetStateRequest::decode(std::span<const std::uint8_t> p) noexcept {
  if (p.size() != kWireSize || !is_valid_station_state(p[0])) return std::nullopt;
  return SetStateRequest{static_cast<StationState>(p[0])};
}

void SubscribeTelemetryRequest::encode(ByteWriter& w) const noexcept {
  w.put_u16(rate_hz);
}

std::optional<SubscribeTelemetryRequest> SubscribeTelemetryRequest::decode(
    std::span<const std::uint8_t> p) noexcept {
  if (p.size() != kWireSize) return std::nullopt;
  ByteReader r(p);
  return SubscribeTelemetryRequest{r.get_u16()};
}

void SubscribeTelemetryReply::encode(ByteWriter& w) const noexcept {
  w.put_u16(rate_hz);
}

std::optional<SubscribeTelemetryReply> SubscribeTelemetryReply::decode(
    std::span<const std::uint8_t> p) noexcept {
  if (p.size() != kWireSize) return std::nullopt;
  ByteReader r(p);
  return SubscribeTelemetryReply{r.get_u16()};
}

void HeartbeatReply::encode(ByteWriter& w) const noexcept {
  w.put_u8(static_cast<std::uint8_t>(state));
  w.put_u8(static_cast<std::uint8_t>(fault));
}

std::optional<HeartbeatReply> HeartbeatReply::decode(std::span<const std::uint8_t> p) noexcept {
  if (p.size() != kWireSize || !is_valid_station_state(p[0]) || !is_valid_fault_code(p[1]))
    return std::nullopt;
  HeartbeatReply m{static_cast<StationState>(p[0]), static_cast<FaultCode>(p[1])};
  if (!fault_consistent(m.state, m.fault)) return std::nullopt;
  return m;
}

void InjectFaultRequest::encode(ByteWriter& w) const noexcept {
  w.put_u8(static_cast<std::uint8_t>(fault));
}

std::optional<InjectFaultRequest> InjectFaultRequest::decode(std::span<const std::uint8_t> p) noexcept {
  if (p.size() != kWireSize || !is_valid_fault_code(p[0]) || p[0] == 0) return std::nullopt;
  return InjectFaultRequest{static_cast<FaultCode>(p[0])};
}

void TelemetryEvent::encode(ByteWriter& w) const noexcept {
  w.put_u32(sequence);
  w.put_u64(station_time_us);
  w.put_u8(static_cast<std::uint8_t>(state));
  w.put_f64(base_y);
  put_joints(w, joints);
}

std::optional<TelemetryEvent> TelemetryEvent::decode(std::span<const std::uint8_t> p) noexcept {
  if (p.size() != kWireSize) return std::nullopt;
  ByteReader r(p);
  TelemetryEvent m;
  m.sequence = r.get_u32();
  m.station_time_us = r.get_u64();
  const std::uint8_t state = r.get_u8();
  if (!is_valid_station_state(state)) return std::nullopt;
  m.state = static_cast<StationState>(state);
  m.base_y = r.get_f64();
  if (!finite(m.base_y) || !get_joints(r, m.joints)) return std::nullopt;
  return m;
}

void ExceptionPayload::encode(ByteWriter& w) const noexcept {
  w.put_u8(static_cast<std::uint8_t>(code));
}

std::optional<ExceptionPayload> ExceptionPayload::decode(std::span<const std::uint8_t> p) noexcept {
  if (p.size() != kWireSize || !is_valid_exception_code(p[0])) return std::nullopt;
  return ExceptionPayload{static_cast<ExceptionCode>(p[0])};
}

std::size_t encode_exception(const FrameHeader& request, std::uint8_t station_id, ExceptionCode code,
                             std::span<std::uint8_t> out) noexcept {
  return encode_message(
      FrameHeader{MessageKind::kException, request.transaction_id, station_id, request.function, 0},
      ExceptionPayload{code}, out);
}

}  // namespace hbeam::protocol
