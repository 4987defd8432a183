#pragma once
// The pure, steppable model of one robot station: lifecycle state machine, watchdog, servo base on
// its linear track and six-axis arm running teach programs. No I/O, no clocks: the owner calls
// step() once per step_dt of station time (the server does it from a timer, tests call it directly).

#include <cstdint>
#include <system_error>

#include "hbeam/protocol/codes.hpp"
#include "hbeam/protocol/errors.hpp"
#include "hbeam/protocol/messages.hpp"
#include "hbeam/station/arm_trajectory.hpp"
#include "hbeam/station/station_config.hpp"

namespace hbeam::station {

/// One station. Commands return an empty error_code on success or a protocol::ExceptionCode as
/// error_code (protocol::exception_category()). The state machine is documented at
/// protocol::StationState; in short, motion (move base, run program) needs OPERATIONAL, and is
/// refused with kFaultActive in FAULT and kWrongState in INIT and SAFE.
///
/// One step does, in order: count the step; trip the watchdog (OPERATIONAL -> SAFE, base stopped)
/// once no master frame came for `watchdog` (rounded up to whole steps); if not OPERATIONAL hold
/// everything; else advance a running program by one step (the base is locked; a move buffered
/// during it becomes the base's target in the step the program ends) or move the base towards its
/// target by at most speed * step_dt, landing exactly on the target, and start a program waiting for
/// the base once it is inside the in-position window (the base lands on its target as it starts).
///
/// Motion queue, as PLCopen's buffered mode: a move asked for while a program runs is buffered (the
/// last one wins) and a program asked for while the base closes in on its target waits for it, so a
/// master can send the next command one step early. stop(), SAFE and FAULT drop both.
/// How a step's instant relates to its schedule (see StationModel::step).
enum class StepTiming : std::uint8_t {
  kOnTime,   ///< run within one step period of its due instant
  kCatchUp,  ///< run a whole period or more late: the station's own thread had stalled
};

class StationModel {
 public:
  /// Validates config (throws std::invalid_argument naming the field) and powers on: INIT, at home.
  explicit StationModel(StationConfig config);

  /// The configuration.
  [[nodiscard]] const StationConfig& config() const noexcept { return config_; }

  /// Requests a lifecycle transition (table at protocol::StationState).
  [[nodiscard]] std::error_code request_state(protocol::StationState target) noexcept;
  /// Commands the base to target_y at speed (capped at vmax). Checks, in order: state (kFaultActive,
  /// kWrongState), target inside [track_min, track_max] and speed > 0 (kOutOfRange, never clamped),
  /// a program waiting for the base (kBusy). A move while the base moves retargets it; a move while a
  /// program runs is buffered until it ends.
  [[nodiscard]] std::error_code move_base(double target_y, double speed) noexcept;
  /// Halts the base where it is; allowed in every state; does not abort a teach program.
  [[nodiscard]] std::error_code stop() noexcept;
  /// Starts a teach program. Checks, in order: state (kFaultActive, kWrongState), role (grip and
  /// rivet need the gripper, weld a welder, kNone is invalid: kBadPayload), a program running or a
  /// move buffered (kBusy). The program lasts grip_steps / rivet_steps / weld_steps steps. While the
  /// base moves it starts once the base is inside the in-position window of its target (at once when
  /// it already is), the base landing on the target; a second request while it waits replaces it.
  [[nodiscard]] std::error_code run_program(protocol::ProgramKind program, std::uint32_t plate_id) noexcept;
  /// Clears a latched fault: FAULT -> SAFE; kWrongState in any other state.
  [[nodiscard]] std::error_code reset_fault() noexcept;
  /// Latches a fault (not kNone) from any state: FAULT, base stopped, a program paused. A second
  /// fault while in FAULT keeps the first code.
  void inject_fault(protocol::FaultCode fault) noexcept;
  /// Notes a frame from the master: restarts the watchdog.
  void feed_watchdog() noexcept { last_frame_step_ = steps_; }

  /// Advances the model by one step_dt. A catch-up step does not count towards the watchdog: frames
  /// the master sent while the station stalled waited unread, and a station on a controller of its
  /// own would have read them between those steps.
  void step(StepTiming timing = StepTiming::kOnTime) noexcept;
  /// Adds dt seconds of station time and runs as many whole steps as are due; returns how many.
  std::uint64_t advance(double dt) noexcept;

  /// Lifecycle state.
  [[nodiscard]] protocol::StationState state() const noexcept { return state_; }
  /// Latched fault (kNone unless FAULT).
  [[nodiscard]] protocol::FaultCode fault() const noexcept { return fault_; }
  /// Base position, m.
  [[nodiscard]] double base_y() const noexcept { return y_; }
  /// Base velocity over the last step, m/s.
  [[nodiscard]] double base_velocity() const noexcept { return v_; }
  /// Base target, m (== base_y() when the base is idle).
  [[nodiscard]] double target_y() const noexcept { return target_y_; }
  /// Effective speed of the current move, m/s (commanded, capped at vmax).
  [[nodiscard]] double commanded_speed() const noexcept { return speed_; }
  /// True while the base has not reached its target.
  [[nodiscard]] bool base_moving() const noexcept { return y_ != target_y_; }
  /// Arm joint angles, rad.
  [[nodiscard]] const protocol::JointArray& joints() const noexcept { return joints_; }
  /// Running (or, outside OPERATIONAL, paused) program; kNone if none.
  [[nodiscard]] protocol::ProgramKind program() const noexcept { return program_; }
  /// Steps of the program done.
  [[nodiscard]] std::uint16_t program_step() const noexcept { return program_step_; }
  /// True while a program waits for the base to come into position.
  [[nodiscard]] bool program_waiting() const noexcept { return waiting_program_ != protocol::ProgramKind::kNone; }
  /// True while a move is buffered behind the running program.
  [[nodiscard]] bool move_buffered() const noexcept { return buffered_move_; }
  /// Plate of the running program (0 if none).
  [[nodiscard]] std::uint32_t plate_id() const noexcept { return plate_id_; }
  /// Duration of a program on this station in steps (0 for kNone).
  [[nodiscard]] std::uint16_t program_steps(protocol::ProgramKind program) const noexcept;
  /// Steps run since power-on.
  [[nodiscard]] std::uint64_t steps() const noexcept { return steps_; }
  /// Station time since power-on, microseconds (steps * step_dt).
  [[nodiscard]] std::uint64_t station_time_us() const noexcept;
  /// Catch-up steps run (the station's own thread stalled a whole step or more).
  [[nodiscard]] std::uint64_t catch_up_steps() const noexcept { return catch_up_steps_; }
  /// Times the watchdog dropped the station to SAFE.
  [[nodiscard]] std::uint64_t watchdog_trips() const noexcept { return watchdog_trips_; }
  /// The watchdog timeout in whole steps (ceil(watchdog / step_dt)).
  [[nodiscard]] std::uint64_t watchdog_steps() const noexcept { return watchdog_steps_; }

  /// Snapshot for a read-state reply.
  [[nodiscard]] protocol::StateReply state_reply() const noexcept;
  /// Identity for an identify reply.
  [[nodiscard]] protocol::IdentifyReply identity() const noexcept;
  /// Telemetry sample (sequence 0; the sender numbers them).
  [[nodiscard]] protocol::TelemetryEvent telemetry() const noexcept;

 private:
  void hold_base() noexcept;
  void begin_program(protocol::ProgramKind program, std::uint32_t plate_id) noexcept;
  [[nodiscard]] std::error_code motion_allowed() const noexcept;

  StationConfig config_;
  std::uint64_t watchdog_steps_ = 0;
  protocol::StationState state_ = protocol::StationState::kInit;
  protocol::FaultCode fault_ = protocol::FaultCode::kNone;
  double y_ = 0.0;
  double v_ = 0.0;
  double target_y_ = 0.0;
  double speed_ = 0.0;
  protocol::JointArray joints_{};
  protocol::ProgramKind program_ = protocol::ProgramKind::kNone;
  std::uint32_t plate_id_ = 0;
  std::uint16_t program_step_ = 0;
  protocol::ProgramKind waiting_program_ = protocol::ProgramKind::kNone;  // starts in position
  std::uint32_t waiting_plate_id_ = 0;
  bool buffered_move_ = false;  // a move to start when the program ends
  double buffered_target_ = 0.0;
  double buffered_speed_ = 0.0;
  ArmTrajectory trajectory_;
  std::uint64_t steps_ = 0;
  std::uint64_t last_frame_step_ = 0;
  std::uint64_t watchdog_trips_ = 0;
  std::uint64_t catch_up_steps_ = 0;
  double pending_time_ = 0.0;  // advance(): station time not yet spent on whole steps
};

}  // namespace hbeam::station
