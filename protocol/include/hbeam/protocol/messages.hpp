#pragma once
// Typed payloads of every function (README "Payloads"). Every payload has a fixed wire size; decode
// checks the exact length, every enum value and that every float is finite, and returns
// std::nullopt otherwise. Floats travel as IEEE-754 binary64 bit patterns, big-endian.
//
// Each request type names its function (kFunction) and its reply type (Reply), so that a client can
// write `call(ReadStateRequest{}) -> StateReply`.

#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>

#include "hbeam/protocol/byte_io.hpp"
#include "hbeam/protocol/codes.hpp"
#include "hbeam/protocol/frame.hpp"

namespace hbeam::protocol {

/// Number of arm joints.
inline constexpr std::size_t kJointCount = 6;
/// Six joint angles in radians, base joint first.
using JointArray = std::array<double, kJointCount>;

/// Empty reply of stop, reset fault and inject fault: success is the reply itself.
struct Ack {
  static constexpr std::size_t kWireSize = 0;  ///< bytes on the wire
  /// Writes nothing: the payload is empty.
  void encode(ByteWriter&) const noexcept {}
  /// Accepts only an empty payload.
  [[nodiscard]] static std::optional<Ack> decode(std::span<const std::uint8_t> p) noexcept;
  /// Field-wise equality (floats compared as values).
  friend bool operator==(const Ack&, const Ack&) = default;
};

/// Reply to identify: what the station is and its limits.
struct IdentifyReply {
  static constexpr std::size_t kWireSize = 35;       ///< bytes on the wire
  StationRole role = StationRole::kGripper;          ///< gripper or welder
  std::uint8_t station_id = 0;                       ///< the station's own id
  std::uint8_t protocol_version = kProtocolVersion;  ///< version the station speaks
  double track_min = 0.0;                            ///< lowest base y, m
  double track_max = 0.0;                            ///< highest base y, m (> track_min)
  double vmax = 0.0;                                 ///< top base speed, m/s (> 0)
  double home_y = 0.0;                               ///< home position, m (inside the track)
  /// Writes the payload (kWireSize bytes, big-endian).
  void encode(ByteWriter& w) const noexcept;
  /// Validates role, finiteness, track_min < track_max, vmax > 0, home inside the track.
  [[nodiscard]] static std::optional<IdentifyReply> decode(std::span<const std::uint8_t> p) noexcept;
  /// Field-wise equality (floats compared as values).
  friend bool operator==(const IdentifyReply&, const IdentifyReply&) = default;
};

/// Request: identify (empty payload).
struct IdentifyRequest {
  static constexpr FunctionCode kFunction = FunctionCode::kIdentify;  ///< function code
  static constexpr std::size_t kWireSize = 0;                         ///< bytes on the wire
  using Reply = IdentifyReply;                                        ///< reply payload type
  /// Writes nothing: the payload is empty.
  void encode(ByteWriter&) const noexcept {}
  /// Accepts only an empty payload.
  [[nodiscard]] static std::optional<IdentifyRequest> decode(std::span<const std::uint8_t> p) noexcept;
  /// Field-wise equality (floats compared as values).
  friend bool operator==(const IdentifyRequest&, const IdentifyRequest&) = default;
};

/// Reply to read state: a full snapshot of the station.
struct StateReply {
  static constexpr std::size_t kWireSize = 91;  ///< bytes on the wire
  StationState state = StationState::kInit;     ///< lifecycle state
  FaultCode fault = FaultCode::kNone;           ///< latched fault (kNone unless FAULT)
  ProgramKind program = ProgramKind::kNone;     ///< running (or paused) program
  std::uint32_t plate_id = 0;                   ///< plate of the program (0 if none)
  std::uint16_t program_step = 0;               ///< steps of the program done
  std::uint16_t program_total = 0;              ///< steps the program lasts
  std::uint64_t station_time_us = 0;            ///< station time (scaled), microseconds
  double base_y = 0.0;                          ///< base position, m
  double base_velocity = 0.0;                   ///< base velocity over the last step, m/s
  double target_y = 0.0;                        ///< base target, m (== base_y when idle)
  JointArray joints{};                          ///< arm joint angles, rad
  /// Writes the payload (kWireSize bytes, big-endian).
  void encode(ByteWriter& w) const noexcept;
  /// Validates enums, finiteness, step <= total, and fault != kNone exactly when state is FAULT.
  [[nodiscard]] static std::optional<StateReply> decode(std::span<const std::uint8_t> p) noexcept;
  /// Field-wise equality (floats compared as values).
  friend bool operator==(const StateReply&, const StateReply&) = default;
};

/// Request: read state (empty payload).
struct ReadStateRequest {
  static constexpr FunctionCode kFunction = FunctionCode::kReadState;  ///< function code
  static constexpr std::size_t kWireSize = 0;                          ///< bytes on the wire
  using Reply = StateReply;                                            ///< reply payload type
  /// Writes nothing: the payload is empty.
  void encode(ByteWriter&) const noexcept {}
  /// Accepts only an empty payload.
  [[nodiscard]] static std::optional<ReadStateRequest> decode(std::span<const std::uint8_t> p) noexcept;
  /// Field-wise equality (floats compared as values).
  friend bool operator==(const ReadStateRequest&, const ReadStateRequest&) = default;
};

/// Reply to move base: the accepted target and the effective speed (capped at vmax).
struct MoveBaseReply {
  static constexpr std::size_t kWireSize = 16;  ///< bytes on the wire
  double target_y = 0.0;                        ///< accepted target, m
  double speed = 0.0;                           ///< effective speed, m/s
  /// Writes the payload (kWireSize bytes, big-endian).
  void encode(ByteWriter& w) const noexcept;
  /// Validates finiteness.
  [[nodiscard]] static std::optional<MoveBaseReply> decode(std::span<const std::uint8_t> p) noexcept;
  /// Field-wise equality (floats compared as values).
  friend bool operator==(const MoveBaseReply&, const MoveBaseReply&) = default;
};

/// Request: move the base to target_y at speed (m/s; capped at vmax; must be > 0).
struct MoveBaseRequest {
  static constexpr FunctionCode kFunction = FunctionCode::kMoveBase;  ///< function code
  static constexpr std::size_t kWireSize = 16;                        ///< bytes on the wire
  using Reply = MoveBaseReply;                                        ///< reply payload type
  double target_y = 0.0;                                              ///< target base y, m
  double speed = 0.0;                                                 ///< commanded speed, m/s
  /// Writes the payload (kWireSize bytes, big-endian).
  void encode(ByteWriter& w) const noexcept;
  /// Validates finiteness (ranges are the station's business: kOutOfRange).
  [[nodiscard]] static std::optional<MoveBaseRequest> decode(std::span<const std::uint8_t> p) noexcept;
  /// Field-wise equality (floats compared as values).
  friend bool operator==(const MoveBaseRequest&, const MoveBaseRequest&) = default;
};

/// Request: stop the base (empty payload).
struct StopRequest {
  static constexpr FunctionCode kFunction = FunctionCode::kStop;  ///< function code
  static constexpr std::size_t kWireSize = 0;                     ///< bytes on the wire
  using Reply = Ack;                                              ///< reply payload type
  /// Writes nothing: the payload is empty.
  void encode(ByteWriter&) const noexcept {}
  /// Accepts only an empty payload.
  [[nodiscard]] static std::optional<StopRequest> decode(std::span<const std::uint8_t> p) noexcept;
  /// Field-wise equality (floats compared as values).
  friend bool operator==(const StopRequest&, const StopRequest&) = default;
};

/// Reply to run program: what started and how many steps it lasts.
struct RunProgramReply {
  static constexpr std::size_t kWireSize = 7;  ///< bytes on the wire
  ProgramKind program = ProgramKind::kGrip;    ///< the started program
  std::uint32_t plate_id = 0;                  ///< its plate
  std::uint16_t total_steps = 0;               ///< its duration in steps
  /// Writes the payload (kWireSize bytes, big-endian).
  void encode(ByteWriter& w) const noexcept;
  /// Validates the program kind (not kNone).
  [[nodiscard]] static std::optional<RunProgramReply> decode(std::span<const std::uint8_t> p) noexcept;
  /// Field-wise equality (floats compared as values).
  friend bool operator==(const RunProgramReply&, const RunProgramReply&) = default;
};

/// Request: run a teach program on a plate.
struct RunProgramRequest {
  static constexpr FunctionCode kFunction = FunctionCode::kRunProgram;  ///< function code
  static constexpr std::size_t kWireSize = 5;                           ///< bytes on the wire
  using Reply = RunProgramReply;                                        ///< reply payload type
  ProgramKind program = ProgramKind::kGrip;                             ///< grip, rivet or weld
  std::uint32_t plate_id = 0;                                           ///< the plate's id
  /// Writes the payload (kWireSize bytes, big-endian).
  void encode(ByteWriter& w) const noexcept;
  /// Validates the program kind (grip, rivet or weld; not kNone).
  [[nodiscard]] static std::optional<RunProgramRequest> decode(std::span<const std::uint8_t> p) noexcept;
  /// Field-wise equality (floats compared as values).
  friend bool operator==(const RunProgramRequest&, const RunProgramRequest&) = default;
};

/// Reply to set state, reset fault and inject fault: the state the station is now in.
struct TransitionReply {
  static constexpr std::size_t kWireSize = 1;  ///< bytes on the wire
  StationState state = StationState::kInit;    ///< the state after the request
  /// Writes the payload (kWireSize bytes, big-endian).
  void encode(ByteWriter& w) const noexcept;
  /// Validates the state value.
  [[nodiscard]] static std::optional<TransitionReply> decode(std::span<const std::uint8_t> p) noexcept;
  /// Field-wise equality (floats compared as values).
  friend bool operator==(const TransitionReply&, const TransitionReply&) = default;
};

/// Request: go to a state (transition table in codes.hpp, at StationState).
struct SetStateRequest {
  static constexpr FunctionCode kFunction = FunctionCode::kSetState;  ///< function code
  static constexpr std::size_t kWireSize = 1;                         ///< bytes on the wire
  using Reply = TransitionReply;                                      ///< reply payload type
  StationState target = StationState::kSafe;                          ///< requested state
  /// Writes the payload (kWireSize bytes, big-endian).
  void encode(ByteWriter& w) const noexcept;
  /// Validates the state value (any defined state; the station refuses illegal transitions).
  [[nodiscard]] static std::optional<SetStateRequest> decode(std::span<const std::uint8_t> p) noexcept;
  /// Field-wise equality (floats compared as values).
  friend bool operator==(const SetStateRequest&, const SetStateRequest&) = default;
};

/// Reply to subscribe telemetry: the accepted rate.
struct SubscribeTelemetryReply {
  static constexpr std::size_t kWireSize = 2;  ///< bytes on the wire
  std::uint16_t rate_hz = 0;                   ///< accepted rate, Hz of station time (0 = off)
  /// Writes the payload (kWireSize bytes, big-endian).
  void encode(ByteWriter& w) const noexcept;
  /// Any value decodes.
  [[nodiscard]] static std::optional<SubscribeTelemetryReply> decode(
      std::span<const std::uint8_t> p) noexcept;
  /// Field-wise equality (floats compared as values).
  friend bool operator==(const SubscribeTelemetryReply&, const SubscribeTelemetryReply&) = default;
};

/// Request: stream telemetry events at rate_hz of station time (0 stops; station limit 1..100).
struct SubscribeTelemetryRequest {
  static constexpr FunctionCode kFunction = FunctionCode::kSubscribeTelemetry;  ///< function code
  static constexpr std::size_t kWireSize = 2;                                   ///< bytes on the wire
  using Reply = SubscribeTelemetryReply;                                        ///< reply payload type
  std::uint16_t rate_hz = 0;                                                    ///< Hz, 0 = off
  /// Writes the payload (kWireSize bytes, big-endian).
  void encode(ByteWriter& w) const noexcept;
  /// Any value decodes (the station checks the range: kOutOfRange).
  [[nodiscard]] static std::optional<SubscribeTelemetryRequest> decode(
      std::span<const std::uint8_t> p) noexcept;
  /// Field-wise equality (floats compared as values).
  friend bool operator==(const SubscribeTelemetryRequest&, const SubscribeTelemetryRequest&) = default;
};

/// Request: reset a latched fault (empty payload).
struct ResetFaultRequest {
  static constexpr FunctionCode kFunction = FunctionCode::kResetFault;  ///< function code
  static constexpr std::size_t kWireSize = 0;                           ///< bytes on the wire
  using Reply = TransitionReply;                                        ///< reply payload type
  /// Writes nothing: the payload is empty.
  void encode(ByteWriter&) const noexcept {}
  /// Accepts only an empty payload.
  [[nodiscard]] static std::optional<ResetFaultRequest> decode(std::span<const std::uint8_t> p) noexcept;
  /// Field-wise equality (floats compared as values).
  friend bool operator==(const ResetFaultRequest&, const ResetFaultRequest&) = default;
};

/// Reply to heartbeat: state and fault, so a master notices a watchdog drop at once.
struct HeartbeatReply {
  static constexpr std::size_t kWireSize = 2;  ///< bytes on the wire
  StationState state = StationState::kInit;    ///< lifecycle state
  FaultCode fault = FaultCode::kNone;          ///< latched fault
  /// Writes the payload (kWireSize bytes, big-endian).
  void encode(ByteWriter& w) const noexcept;
  /// Validates enums and fault != kNone exactly when state is FAULT.
  [[nodiscard]] static std::optional<HeartbeatReply> decode(std::span<const std::uint8_t> p) noexcept;
  /// Field-wise equality (floats compared as values).
  friend bool operator==(const HeartbeatReply&, const HeartbeatReply&) = default;
};

/// Request: heartbeat (empty payload). Any valid frame feeds the watchdog; this one does nothing else.
struct HeartbeatRequest {
  static constexpr FunctionCode kFunction = FunctionCode::kHeartbeat;  ///< function code
  static constexpr std::size_t kWireSize = 0;                          ///< bytes on the wire
  using Reply = HeartbeatReply;                                        ///< reply payload type
  /// Writes nothing: the payload is empty.
  void encode(ByteWriter&) const noexcept {}
  /// Accepts only an empty payload.
  [[nodiscard]] static std::optional<HeartbeatRequest> decode(std::span<const std::uint8_t> p) noexcept;
  /// Field-wise equality (floats compared as values).
  friend bool operator==(const HeartbeatRequest&, const HeartbeatRequest&) = default;
};

/// Request (emulated stations only): latch a fault, to test a master's fault handling.
struct InjectFaultRequest {
  static constexpr FunctionCode kFunction = FunctionCode::kInjectFault;  ///< function code
  static constexpr std::size_t kWireSize = 1;                            ///< bytes on the wire
  using Reply = TransitionReply;                                         ///< reply payload type
  FaultCode fault = FaultCode::kServo;                                   ///< fault to latch (not kNone)
  /// Writes the payload (kWireSize bytes, big-endian).
  void encode(ByteWriter& w) const noexcept;
  /// Validates the fault code (not kNone).
  [[nodiscard]] static std::optional<InjectFaultRequest> decode(std::span<const std::uint8_t> p) noexcept;
  /// Field-wise equality (floats compared as values).
  friend bool operator==(const InjectFaultRequest&, const InjectFaultRequest&) = default;
};

/// Event: one telemetry sample (kind kEvent, function kTelemetry, transaction id 0).
struct TelemetryEvent {
  static constexpr FunctionCode kFunction = FunctionCode::kTelemetry;  ///< function code
  static constexpr std::size_t kWireSize = 69;                         ///< bytes on the wire
  std::uint32_t sequence = 0;                                          ///< 0, 1, 2... per subscription
  std::uint64_t station_time_us = 0;                                   ///< station time, microseconds
  StationState state = StationState::kInit;                            ///< lifecycle state
  double base_y = 0.0;                                                 ///< base position, m
  JointArray joints{};                                                 ///< joint angles, rad
  /// Writes the payload (kWireSize bytes, big-endian).
  void encode(ByteWriter& w) const noexcept;
  /// Validates the state value and finiteness.
  [[nodiscard]] static std::optional<TelemetryEvent> decode(std::span<const std::uint8_t> p) noexcept;
  /// Field-wise equality (floats compared as values).
  friend bool operator==(const TelemetryEvent&, const TelemetryEvent&) = default;
};

/// Payload of a kException frame.
struct ExceptionPayload {
  static constexpr std::size_t kWireSize = 1;            ///< bytes on the wire
  ExceptionCode code = ExceptionCode::kUnknownFunction;  ///< why the request was refused
  /// Writes the payload (kWireSize bytes, big-endian).
  void encode(ByteWriter& w) const noexcept;
  /// Validates the code.
  [[nodiscard]] static std::optional<ExceptionPayload> decode(std::span<const std::uint8_t> p) noexcept;
  /// Field-wise equality (floats compared as values).
  friend bool operator==(const ExceptionPayload&, const ExceptionPayload&) = default;
};

/// Encodes header + payload + CRC into out; returns the frame size, or 0 if out is too small.
template <class Payload>
[[nodiscard]] std::size_t encode_message(FrameHeader header, const Payload& payload,
                                         std::span<std::uint8_t> out) noexcept {
  static_assert(Payload::kWireSize <= kMaxPayloadSize);
  if (out.size() < kHeaderSize + Payload::kWireSize + kCrcSize) return 0;
  ByteWriter w(out.subspan(kHeaderSize, Payload::kWireSize));
  payload.encode(w);
  header.payload_length = static_cast<std::uint16_t>(Payload::kWireSize);
  return seal_frame(header, Payload::kWireSize, out);
}

/// Encodes a request frame for station_id with transaction id txn.
template <class Request>
[[nodiscard]] std::size_t encode_request(std::uint16_t txn, std::uint8_t station_id, const Request& req,
                                         std::span<std::uint8_t> out) noexcept {
  return encode_message(FrameHeader{MessageKind::kRequest, txn, station_id, Request::kFunction, 0}, req, out);
}

/// Encodes an exception frame answering the request header `request`, from station_id.
[[nodiscard]] std::size_t encode_exception(const FrameHeader& request, std::uint8_t station_id,
                                           ExceptionCode code, std::span<std::uint8_t> out) noexcept;

/// Encodes a response frame answering the request header `request`, from station_id.
template <class Reply>
[[nodiscard]] std::size_t encode_response(const FrameHeader& request, std::uint8_t station_id,
                                          const Reply& reply, std::span<std::uint8_t> out) noexcept {
  return encode_message(
      FrameHeader{MessageKind::kResponse, request.transaction_id, station_id, request.function, 0}, reply,
      out);
}

}  // namespace hbeam::protocol
