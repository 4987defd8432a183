#pragma once
// The one-byte codes of the station protocol (wire values; see protocol/README.md).

#include <cstdint>
#include <string_view>

namespace hbeam::protocol {

/// Protocol version carried in every frame header; see README "Versioning".
inline constexpr std::uint8_t kProtocolVersion = 1;

/// Station id a master may use before it knows the station's id (the station answers with its own).
inline constexpr std::uint8_t kAnyStation = 0xFF;

/// What a frame is: a master's request, a station's reply, its refusal, or an unsolicited event.
enum class MessageKind : std::uint8_t {
  kRequest = 1,    ///< master -> station
  kResponse = 2,   ///< station -> master, echoes the request's transaction id and function
  kException = 3,  ///< station -> master, a refused request; payload is one ExceptionCode
  kEvent = 4,      ///< station -> master, unsolicited (telemetry); transaction id 0
};

/// Function codes. Unknown codes are not a framing error: the station answers kUnknownFunction.
enum class FunctionCode : std::uint8_t {
  kIdentify = 0x01,            ///< who are you: role, id, version, track, vmax, home
  kReadState = 0x02,           ///< full state snapshot
  kMoveBase = 0x03,            ///< move the servo base to a target y at a speed
  kStop = 0x04,                ///< halt the base where it is (allowed in every state)
  kRunProgram = 0x05,          ///< run a teach program: grip, rivet or weld a plate
  kSetState = 0x06,            ///< request a state transition (SAFE, OPERATIONAL)
  kSubscribeTelemetry = 0x07,  ///< set the telemetry rate in Hz of station time (0 = off)
  kResetFault = 0x08,          ///< clear a latched fault: FAULT -> SAFE
  kHeartbeat = 0x09,           ///< keep the watchdog fed; replies state and fault
  kTelemetry = 0x0A,           ///< event only: six-axis telemetry sample
  kInjectFault = 0x41,         ///< emulated stations only: latch a fault, for testing masters
};

/// Why a station refused a request (payload of a kException frame).
enum class ExceptionCode : std::uint8_t {
  kUnknownFunction = 1,  ///< the function code is not implemented
  kBadPayload = 2,       ///< wrong length, invalid enum value, non-finite float, or wrong role
  kOutOfRange = 3,       ///< a value outside the station's limits (track, speed, rate)
  kBusy = 4,             ///< the station is doing something that excludes this request
  kWrongState = 5,       ///< not allowed in the current station state
  kFaultActive = 6,      ///< a fault is latched; only reset-fault is accepted
  kWrongStation = 7,     ///< the frame is addressed to another station id
};

/// Station lifecycle state, modelled on EtherCAT's and ros2_control's lifecycles.
///
///   INIT --(set SAFE)--> SAFE --(set OPERATIONAL)--> OPERATIONAL
///                        SAFE <--(set SAFE | watchdog)-- OPERATIONAL
///   any --(fault)--> FAULT --(reset fault)--> SAFE
///
/// - INIT: after power-on. Reads (identify, read state, heartbeat, subscribe) and stop are allowed.
///   Set SAFE leaves it, and so does a fault (to FAULT); INIT is never re-entered.
/// - SAFE: outputs held (base stopped, a teach program paused where it is); reads allowed.
/// - OPERATIONAL: motion allowed (move base, run program). Watchdog expiry or a SAFE request stops
///   the base and drops to SAFE; a paused program resumes on the next OPERATIONAL.
/// - FAULT: latched, outputs held. Every request but reads, stop and reset fault is refused with
///   kFaultActive (set-state included); reset fault goes to SAFE only.
/// Requesting the current state is an accepted no-op; every other transition is kWrongState.
enum class StationState : std::uint8_t {
  kInit = 0,         ///< powered on, not yet configured by a master
  kSafe = 1,         ///< outputs held, reads allowed
  kOperational = 2,  ///< motion allowed
  kFault = 3,        ///< latched fault, outputs held
};

/// The robot a station drives.
enum class StationRole : std::uint8_t {
  kGripper = 1,  ///< the gripping robot G: grips and rivets
  kWelder = 2,   ///< a welding robot W1..W4: welds
};

/// A teach program.
enum class ProgramKind : std::uint8_t {
  kNone = 0,   ///< no program running (state replies only)
  kGrip = 1,   ///< G grips a plate from the stack (10 steps)
  kRivet = 2,  ///< G rivets a plate to the beam (20 steps)
  kWeld = 3,   ///< a welder welds a plate (20 steps)
};

/// A latched fault.
enum class FaultCode : std::uint8_t {
  kNone = 0,           ///< no fault
  kServo = 1,          ///< base servo drive fault
  kArm = 2,            ///< arm drive or tool fault
  kEmergencyStop = 3,  ///< emergency stop pressed
};

/// True if v is a defined MessageKind.
[[nodiscard]] constexpr bool is_valid_message_kind(std::uint8_t v) noexcept {
  return v >= 1 && v <= 4;
}
/// True if v is a defined ExceptionCode.
[[nodiscard]] constexpr bool is_valid_exception_code(std::uint8_t v) noexcept {
  return v >= 1 && v <= 7;
}
/// True if v is a defined StationState.
[[nodiscard]] constexpr bool is_valid_station_state(std::uint8_t v) noexcept {
  return v <= 3;
}
/// True if v is a defined StationRole.
[[nodiscard]] constexpr bool is_valid_station_role(std::uint8_t v) noexcept {
  return v == 1 || v == 2;
}
/// True if v is a defined ProgramKind (kNone included).
[[nodiscard]] constexpr bool is_valid_program_kind(std::uint8_t v) noexcept {
  return v <= 3;
}
/// True if v is a defined FaultCode (kNone included).
[[nodiscard]] constexpr bool is_valid_fault_code(std::uint8_t v) noexcept {
  return v <= 3;
}

/// Short upper-case name, e.g. "OPERATIONAL".
[[nodiscard]] std::string_view to_string(StationState s) noexcept;
/// Short name, e.g. "gripper".
[[nodiscard]] std::string_view to_string(StationRole r) noexcept;
/// Short name, e.g. "rivet".
[[nodiscard]] std::string_view to_string(ProgramKind p) noexcept;
/// Short name, e.g. "servo".
[[nodiscard]] std::string_view to_string(FaultCode f) noexcept;
/// Short name, e.g. "read_state"; "unknown" for undefined codes.
[[nodiscard]] std::string_view to_string(FunctionCode f) noexcept;
/// Short name, e.g. "request".
[[nodiscard]] std::string_view to_string(MessageKind k) noexcept;

}  // namespace hbeam::protocol
