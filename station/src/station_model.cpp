#include "hbeam/station/station_model.hpp"

#include <algorithm>
#include <cmath>
#include <utility>

namespace hbeam::station {

using protocol::ExceptionCode;
using protocol::FaultCode;
using protocol::ProgramKind;
using protocol::StationRole;
using protocol::StationState;

namespace {

// Arrival tolerance: a remaining distance within this of one step's travel lands on the target,
// so that 1.0 m at 0.2 m a step takes 5 steps despite rounding.
constexpr double kArrivalEpsilon = 1e-9;

}  // namespace

StationModel::StationModel(StationConfig config) : config_(std::move(config)) {
  config_.validate();
  const double wd_s = static_cast<double>(config_.watchdog.count()) / 1000.0;
  watchdog_steps_ = static_cast<std::uint64_t>(std::ceil(wd_s / config_.step_dt - kArrivalEpsilon));
  watchdog_steps_ = std::max<std::uint64_t>(watchdog_steps_, 1);
  y_ = config_.home_y;
  target_y_ = y_;
}

std::error_code StationModel::motion_allowed() const noexcept {
  if (state_ == StationState::kFault) return ExceptionCode::kFaultActive;
  if (state_ != StationState::kOperational) return ExceptionCode::kWrongState;
  return {};
}

void StationModel::hold_base() noexcept {
  target_y_ = y_;
  v_ = 0.0;
  waiting_program_ = ProgramKind::kNone;  // nothing queued survives a stop
  buffered_move_ = false;
}

std::error_code StationModel::request_state(StationState target) noexcept {
  if (state_ == StationState::kFault) return ExceptionCode::kFaultActive;
  if (target == state_) return {};
  const bool allowed = (state_ == StationState::kInit && target == StationState::kSafe) ||
                       (state_ == StationState::kSafe && target == StationState::kOperational) ||
                       (state_ == StationState::kOperational && target == StationState::kSafe);
  if (!allowed) return ExceptionCode::kWrongState;
  if (target == StationState::kSafe) hold_base();
  if (target == StationState::kOperational) feed_watchdog();  // a fresh watchdog period
  state_ = target;
  return {};
}

std::error_code StationModel::move_base(double target_y, double speed) noexcept {
  if (const auto ec = motion_allowed()) return ec;
  if (!std::isfinite(target_y) || target_y < config_.track_min || target_y > config_.track_max) {
    return ExceptionCode::kOutOfRange;
  }
  if (!std::isfinite(speed) || !(speed > 0.0)) return ExceptionCode::kOutOfRange;
  if (waiting_program_ != ProgramKind::kNone) return ExceptionCode::kBusy;
  if (program_ != ProgramKind::kNone) {
    buffered_move_ = true;
    buffered_target_ = target_y;
    buffered_speed_ = std::min(speed, config_.vmax);
    return {};
  }
  target_y_ = target_y;
  speed_ = std::min(speed, config_.vmax);
  return {};
}

std::error_code StationModel::stop() noexcept {
  hold_base();
  return {};
}

std::uint16_t StationModel::program_steps(ProgramKind program) const noexcept {
  switch (program) {
    case ProgramKind::kGrip:
      return config_.grip_steps;
    case ProgramKind::kRivet:
      return config_.rivet_steps;
    case ProgramKind::kWeld:
      return config_.weld_steps;
    case ProgramKind::kNone:
      return 0;
  }
  return 0;
}

std::error_code StationModel::run_program(ProgramKind program, std::uint32_t plate_id) noexcept {
  if (const auto ec = motion_allowed()) return ec;
  const bool gripper = config_.role == StationRole::kGripper;
  const bool fits = (gripper && (program == ProgramKind::kGrip || program == ProgramKind::kRivet)) ||
                    (!gripper && program == ProgramKind::kWeld);
  if (!fits) return ExceptionCode::kBadPayload;
  if (program_ != ProgramKind::kNone || buffered_move_) return ExceptionCode::kBusy;
  if (base_moving() && std::abs(target_y_ - y_) > config_.in_position_window + kArrivalEpsilon) {
    waiting_program_ = program;
    waiting_plate_id_ = plate_id;
    return {};
  }
  waiting_program_ = ProgramKind::kNone;
  begin_program(program, plate_id);
  return {};
}

void StationModel::begin_program(ProgramKind program, std::uint32_t plate_id) noexcept {
  y_ = target_y_;  // inside the in-position window: the base finishes positioning as the arm starts
  program_ = program;
  plate_id_ = plate_id;
  program_step_ = 0;
  trajectory_ = ArmTrajectory(program, program_steps(program));
  v_ = 0.0;
}

std::error_code StationModel::reset_fault() noexcept {
  if (state_ != StationState::kFault) return ExceptionCode::kWrongState;
  fault_ = FaultCode::kNone;
  state_ = StationState::kSafe;
  return {};
}

void StationModel::inject_fault(FaultCode fault) noexcept {
  if (fault == FaultCode::kNone) return;
  hold_base();
  if (state_ == StationState::kFault) return;  // latched: the first fault stays
  state_ = StationState::kFault;
  fault_ = fault;
}

void StationModel::step(StepTiming timing) noexcept {
  ++steps_;
  if (timing == StepTiming::kCatchUp) {
    ++catch_up_steps_;
    ++last_frame_step_;  // the silence the watchdog counts does not grow
  }
  if (state_ == StationState::kOperational && steps_ - last_frame_step_ >= watchdog_steps_) {
    ++watchdog_trips_;
    hold_base();
    state_ = StationState::kSafe;
  }
  if (state_ != StationState::kOperational) {
    v_ = 0.0;  // outputs held
    return;
  }
  if (program_ != ProgramKind::kNone) {
    ++program_step_;
    joints_ = trajectory_.at(program_step_);
    v_ = 0.0;
    if (program_step_ >= trajectory_.total_steps()) {
      joints_ = kZeroPose;
      program_ = ProgramKind::kNone;
      plate_id_ = 0;
      program_step_ = 0;
      if (buffered_move_) {
        buffered_move_ = false;
        target_y_ = buffered_target_;
        speed_ = buffered_speed_;
      }
    }
    return;
  }
  const double remaining = target_y_ - y_;
  if (remaining == 0.0) {
    v_ = 0.0;
    return;
  }
  const double reach = speed_ * config_.step_dt;
  if (std::abs(remaining) <= reach + kArrivalEpsilon) {
    y_ = target_y_;
    v_ = remaining / config_.step_dt;
  } else {
    const double dir = remaining > 0.0 ? 1.0 : -1.0;
    y_ = std::clamp(y_ + dir * reach, config_.track_min, config_.track_max);
    v_ = dir * speed_;
  }
  if (waiting_program_ != ProgramKind::kNone &&
      std::abs(target_y_ - y_) <= config_.in_position_window + kArrivalEpsilon) {
    const ProgramKind program = waiting_program_;
    waiting_program_ = ProgramKind::kNone;
    begin_program(program, waiting_plate_id_);
  }
}

std::uint64_t StationModel::advance(double dt) noexcept {
  if (!std::isfinite(dt) || dt <= 0.0) return 0;
  pending_time_ += dt;
  std::uint64_t n = 0;
  // The epsilon lets ten advance(0.01) calls make one 0.1 s step.
  while (pending_time_ + kArrivalEpsilon >= config_.step_dt) {
    pending_time_ -= config_.step_dt;
    step();
    ++n;
  }
  pending_time_ = std::max(pending_time_, 0.0);
  return n;
}

std::uint64_t StationModel::station_time_us() const noexcept {
  return static_cast<std::uint64_t>(std::llround(static_cast<double>(steps_) * config_.step_dt * 1e6));
}

protocol::StateReply StationModel::state_reply() const noexcept {
  protocol::StateReply r;
  r.state = state_;
  r.fault = fault_;
  r.program = program_;
  r.plate_id = plate_id_;
  r.program_step = program_step_;
  r.program_total = program_steps(program_);
  r.station_time_us = station_time_us();
  r.base_y = y_;
  r.base_velocity = v_;
  r.target_y = target_y_;
  r.joints = joints_;
  return r;
}

protocol::IdentifyReply StationModel::identity() const noexcept {
  protocol::IdentifyReply r;
  r.role = config_.role;
  r.station_id = config_.id;
  r.protocol_version = protocol::kProtocolVersion;
  r.track_min = config_.track_min;
  r.track_max = config_.track_max;
  r.vmax = config_.vmax;
  r.home_y = config_.home_y;
  return r;
}

protocol::TelemetryEvent StationModel::telemetry() const noexcept {
  protocol::TelemetryEvent e;
  e.station_time_us = station_time_us();
  e.state = state_;
  e.base_y = y_;
  e.joints = joints_;
  return e;
}

}  // namespace hbeam::station
