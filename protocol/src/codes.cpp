#include "hbeam/protocol/codes.hpp"

namespace hbeam::protocol {

std::string_view to_string(StationState s) noexcept {
  switch (s) {
    case StationState::kInit:
      return "INIT";
    case StationState::kSafe:
      return "SAFE";
    case StationState::kOperational:
      return "OPERATIONAL";
    case StationState::kFault:
      return "FAULT";
  }
  return "unknown";
}

std::string_view to_string(StationRole r) noexcept {
  switch (r) {
    case StationRole::kGripper:
      return "gripper";
    case StationRole::kWelder:
      return "welder";
  }
  return "unknown";
}

std::string_view to_string(ProgramKind p) noexcept {
  switch (p) {
    case ProgramKind::kNone:
      return "none";
    case ProgramKind::kGrip:
      return "grip";
    case ProgramKind::kRivet:
      return "rivet";
    case ProgramKind::kWeld:
      return "weld";
  }
  return "unknown";
}

std::string_view to_string(FaultCode f) noexcept {
  switch (f) {
    case FaultCode::kNone:
      return "none";
    case FaultCode::kServo:
      return "servo";
    case FaultCode::kArm:
      return "arm";
    case FaultCode::kEmergencyStop:
      return "emergency_stop";
  }
  return "unknown";
}

std::string_view to_string(FunctionCode f) noexcept {
  switch (f) {
    case FunctionCode::kIdentify:
      return "identify";
    case FunctionCode::kReadState:
      return "read_state";
    case FunctionCode::kMoveBase:
      return "move_base";
    case FunctionCode::kStop:
      return "stop";
    case FunctionCode::kRunProgram:
      return "run_program";
    case FunctionCode::kSetState:
      return "set_state";
    case FunctionCode::kSubscribeTelemetry:
      return "subscribe_telemetry";
    case FunctionCode::kResetFault:
      return "reset_fault";
    case FunctionCode::kHeartbeat:
      return "heartbeat";
    case FunctionCode::kTelemetry:
      return "telemetry";
    case FunctionCode::kInjectFault:
      return "inject_fault";
  }
  return "unknown";
}

std::string_view to_string(MessageKind k) noexcept {
  switch (k) {
    case MessageKind::kRequest:
      return "request";
    case MessageKind::kResponse:
      return "response";
    case MessageKind::kException:
      return "exception";
    case MessageKind::kEvent:
      return "event";
  }
  return "unknown";
}

}  // namespace hbeam::protocol
