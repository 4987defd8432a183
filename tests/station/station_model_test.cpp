#include "hbeam/station/station_model.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

namespace hbeam::station {
namespace {

using protocol::ExceptionCode;
using protocol::FaultCode;
using protocol::ProgramKind;
using protocol::StationRole;
using protocol::StationState;

StationModel gripper() {
  return StationModel(StationConfig::defaults(StationRole::kGripper, 0));
}
StationModel welder(std::uint8_t id) {
  return StationModel(StationConfig::defaults(StationRole::kWelder, id));
}

void make_operational(StationModel& m) {
  ASSERT_FALSE(m.request_state(StationState::kSafe));
  ASSERT_FALSE(m.request_state(StationState::kOperational));
  ASSERT_EQ(m.state(), StationState::kOperational);
}

// A master that talks every step: feed the watchdog, then step.
void run(StationModel& m, int steps) {
  for (int i = 0; i < steps; ++i) {
    m.feed_watchdog();
    m.step();
  }
}

// ---- state machine -------------------------------------------------------------------------------

TEST(StateMachine, PowersOnInInitAtHome) {
  const StationModel g = gripper();
  EXPECT_EQ(g.state(), StationState::kInit);
  EXPECT_EQ(g.base_y(), 0.0);
  const StationModel w2 = welder(2);
  EXPECT_EQ(w2.base_y(), 8.0);
  EXPECT_EQ(w2.fault(), FaultCode::kNone);
  EXPECT_EQ(w2.joints(), kZeroPose);
}

TEST(StateMachine, AllowedTransitions) {
  StationModel m = gripper();
  EXPECT_FALSE(m.request_state(StationState::kInit));  // no-op
  EXPECT_FALSE(m.request_state(StationState::kSafe));  // INIT -> SAFE
  EXPECT_EQ(m.state(), StationState::kSafe);
  EXPECT_FALSE(m.request_state(StationState::kSafe));         // no-op
  EXPECT_FALSE(m.request_state(StationState::kOperational));  // SAFE -> OPERATIONAL
  EXPECT_EQ(m.state(), StationState::kOperational);
  EXPECT_FALSE(m.request_state(StationState::kOperational));  // no-op
  EXPECT_FALSE(m.request_state(StationState::kSafe));         // OPERATIONAL -> SAFE
  EXPECT_EQ(m.state(), StationState::kSafe);
  m.inject_fault(FaultCode::kServo);  // SAFE -> FAULT
  EXPECT_EQ(m.state(), StationState::kFault);
  EXPECT_EQ(m.fault(), FaultCode::kServo);
  EXPECT_FALSE(m.reset_fault());  // FAULT -> SAFE
  EXPECT_EQ(m.state(), StationState::kSafe);
  EXPECT_EQ(m.fault(), FaultCode::kNone);
}

TEST(StateMachine, FaultFromEveryState) {
  {
    StationModel m = gripper();
    m.inject_fault(FaultCode::kArm);  // from INIT
    EXPECT_EQ(m.state(), StationState::kFault);
    EXPECT_FALSE(m.reset_fault());
    EXPECT_EQ(m.state(), StationState::kSafe);  // reset goes to SAFE, not back to INIT
  }
  {
    StationModel m = gripper();
    make_operational(m);
    m.inject_fault(FaultCode::kEmergencyStop);  // from OPERATIONAL
    EXPECT_EQ(m.state(), StationState::kFault);
    m.inject_fault(FaultCode::kServo);  // latched: the first code stays
    EXPECT_EQ(m.fault(), FaultCode::kEmergencyStop);
  }
}

TEST(StateMachine, RefusedTransitions) {
  StationModel m = gripper();
  EXPECT_EQ(m.request_state(StationState::kOperational), ExceptionCode::kWrongState);  // INIT -> OP
  EXPECT_EQ(m.request_state(StationState::kFault), ExceptionCode::kWrongState);
  EXPECT_EQ(m.reset_fault(), ExceptionCode::kWrongState);  // nothing to reset
  EXPECT_EQ(m.state(), StationState::kInit);
  ASSERT_FALSE(m.request_state(StationState::kSafe));
  EXPECT_EQ(m.request_state(StationState::kInit), ExceptionCode::kWrongState);  // SAFE -> INIT
  ASSERT_FALSE(m.request_state(StationState::kOperational));
  EXPECT_EQ(m.request_state(StationState::kInit), ExceptionCode::kWrongState);  // OP -> INIT
  EXPECT_EQ(m.request_state(StationState::kFault), ExceptionCode::kWrongState);
  EXPECT_EQ(m.reset_fault(), ExceptionCode::kWrongState);
  EXPECT_EQ(m.state(), StationState::kOperational);
  m.inject_fault(FaultCode::kServo);
  EXPECT_EQ(m.request_state(StationState::kSafe), ExceptionCode::kFaultActive);  // only reset leaves FAULT
  EXPECT_EQ(m.request_state(StationState::kOperational), ExceptionCode::kFaultActive);
  EXPECT_EQ(m.request_state(StationState::kFault), ExceptionCode::kFaultActive);
  EXPECT_EQ(m.state(), StationState::kFault);
}

TEST(StateMachine, MotionOnlyInOperational) {
  StationModel m = gripper();
  EXPECT_EQ(m.move_base(1.0, 1.0), ExceptionCode::kWrongState);  // INIT
  EXPECT_EQ(m.run_program(ProgramKind::kGrip, 1), ExceptionCode::kWrongState);
  ASSERT_FALSE(m.request_state(StationState::kSafe));
  EXPECT_EQ(m.move_base(1.0, 1.0), ExceptionCode::kWrongState);  // SAFE
  EXPECT_EQ(m.run_program(ProgramKind::kGrip, 1), ExceptionCode::kWrongState);
  m.inject_fault(FaultCode::kServo);
  EXPECT_EQ(m.move_base(1.0, 1.0), ExceptionCode::kFaultActive);  // FAULT
  EXPECT_EQ(m.run_program(ProgramKind::kGrip, 1), ExceptionCode::kFaultActive);
  EXPECT_FALSE(m.stop());  // stop is always allowed
  EXPECT_EQ(m.target_y(), 0.0);
}

// ---- kinematics ----------------------------------------------------------------------------------

TEST(Kinematics, GripperMovesPointTwoMetresAStep) {
  StationModel m = gripper();
  make_operational(m);
  ASSERT_FALSE(m.move_base(1.0, 2.0));
  run(m, 1);
  EXPECT_NEAR(m.base_y(), 0.2, 1e-12);
  EXPECT_EQ(m.base_velocity(), 2.0);
  run(m, 3);
  EXPECT_NEAR(m.base_y(), 0.8, 1e-12);
  EXPECT_TRUE(m.base_moving());
  run(m, 1);  // 1.0 / 0.2 = 5 steps, landing exactly
  EXPECT_EQ(m.base_y(), 1.0);
  EXPECT_FALSE(m.base_moving());
  run(m, 1);
  EXPECT_EQ(m.base_velocity(), 0.0);
  EXPECT_EQ(m.base_y(), 1.0);
  EXPECT_EQ(m.steps(), 6U);
  EXPECT_EQ(m.station_time_us(), 600'000U);
}

TEST(Kinematics, SpeedIsCappedAtVmax) {
  StationModel m = gripper();
  make_operational(m);
  ASSERT_FALSE(m.move_base(1.0, 5.0));
  EXPECT_EQ(m.commanded_speed(), 2.0);
  run(m, 4);
  EXPECT_TRUE(m.base_moving());
  run(m, 1);
  EXPECT_EQ(m.base_y(), 1.0);
}

TEST(Kinematics, SlowerSpeedAndPartialLastStep) {
  StationModel m = gripper();
  make_operational(m);
  ASSERT_FALSE(m.move_base(0.5, 2.0));  // 0.2, 0.4, then 0.1 of the last step
  run(m, 2);
  EXPECT_NEAR(m.base_y(), 0.4, 1e-12);
  run(m, 1);
  EXPECT_EQ(m.base_y(), 0.5);
  EXPECT_NEAR(m.base_velocity(), 1.0, 1e-9);  // 0.1 m in 0.1 s
  ASSERT_FALSE(m.move_base(0.0, 0.5));        // 0.05 m a step: 10 steps back home
  run(m, 9);
  EXPECT_NEAR(m.base_y(), 0.05, 1e-12);
  EXPECT_EQ(m.base_velocity(), -0.5);
  run(m, 1);
  EXPECT_EQ(m.base_y(), 0.0);
}

TEST(Kinematics, HighWelderFromHome) {
  StationModel m = welder(2);  // home 8.0, 0.3 m a step
  make_operational(m);
  ASSERT_FALSE(m.move_base(5.0, 3.0));
  run(m, 3);
  EXPECT_NEAR(m.base_y(), 7.1, 1e-12);
  run(m, 6);
  EXPECT_TRUE(m.base_moving());
  run(m, 1);  // 3.0 / 0.3 = 10 steps
  EXPECT_EQ(m.base_y(), 5.0);
}

TEST(Kinematics, RetargetWhileMoving) {
  StationModel m = gripper();
  make_operational(m);
  ASSERT_FALSE(m.move_base(8.0, 2.0));
  run(m, 5);  // at 1.0
  ASSERT_FALSE(m.move_base(0.4, 2.0));
  run(m, 3);  // 0.8, 0.6, 0.4
  EXPECT_NEAR(m.base_y(), 0.4, 1e-9);
  EXPECT_FALSE(m.base_moving());
}

TEST(Kinematics, OutOfRangeIsRefusedNotClamped) {
  StationModel g = gripper();
  make_operational(g);
  EXPECT_EQ(g.move_base(8.01, 1.0), ExceptionCode::kOutOfRange);
  EXPECT_EQ(g.move_base(-0.1, 1.0), ExceptionCode::kOutOfRange);
  EXPECT_EQ(g.move_base(std::numeric_limits<double>::quiet_NaN(), 1.0), ExceptionCode::kOutOfRange);
  EXPECT_EQ(g.move_base(4.0, 0.0), ExceptionCode::kOutOfRange);
  EXPECT_EQ(g.move_base(4.0, -1.0), ExceptionCode::kOutOfRange);
  EXPECT_FALSE(g.base_moving());
  EXPECT_FALSE(g.move_base(8.0, 1.0));  // the end of the track itself is fine
  StationModel w1 = welder(1);          // [0, 7]
  make_operational(w1);
  EXPECT_EQ(w1.move_base(7.5, 3.0), ExceptionCode::kOutOfRange);
  EXPECT_FALSE(w1.move_base(7.0, 3.0));
  StationModel w4 = welder(4);  // [1, 8]
  make_operational(w4);
  EXPECT_EQ(w4.move_base(0.5, 3.0), ExceptionCode::kOutOfRange);
  EXPECT_FALSE(w4.move_base(1.0, 3.0));
}

TEST(Kinematics, ArmStaysAtZeroWhileTheBaseMoves) {
  StationModel m = welder(3);
  make_operational(m);
  ASSERT_FALSE(m.move_base(6.0, 3.0));
  for (int i = 0; i < 20; ++i) {
    run(m, 1);
    EXPECT_EQ(m.joints(), kZeroPose);
  }
  EXPECT_EQ(m.base_y(), 6.0);
}

// ---- teach programs --------------------------------------------------------------------------------

TEST(Programs, GripLastsTenSteps) {
  StationModel m = gripper();
  make_operational(m);
  ASSERT_FALSE(m.run_program(ProgramKind::kGrip, 7));
  EXPECT_EQ(m.program(), ProgramKind::kGrip);
  EXPECT_EQ(m.plate_id(), 7U);
  run(m, 9);
  EXPECT_EQ(m.program(), ProgramKind::kGrip);
  EXPECT_EQ(m.program_step(), 9);
  EXPECT_NE(m.joints(), kZeroPose);
  const auto s = m.state_reply();
  EXPECT_EQ(s.program_step, 9);
  EXPECT_EQ(s.program_total, 10);
  run(m, 1);
  EXPECT_EQ(m.program(), ProgramKind::kNone);
  EXPECT_EQ(m.joints(), kZeroPose);
  EXPECT_EQ(m.plate_id(), 0U);
}

TEST(Programs, RivetAndWeldLastTwentySteps) {
  StationModel g = gripper();
  make_operational(g);
  ASSERT_FALSE(g.run_program(ProgramKind::kRivet, 3));
  run(g, 19);
  EXPECT_EQ(g.program(), ProgramKind::kRivet);
  run(g, 1);
  EXPECT_EQ(g.program(), ProgramKind::kNone);
  EXPECT_EQ(g.joints(), kZeroPose);

  StationModel w = welder(1);
  make_operational(w);
  ASSERT_FALSE(w.run_program(ProgramKind::kWeld, 3));
  run(w, 19);
  EXPECT_EQ(w.program(), ProgramKind::kWeld);
  EXPECT_EQ(w.program_step(), 19);
  run(w, 1);
  EXPECT_EQ(w.program(), ProgramKind::kNone);
  EXPECT_EQ(w.joints(), kZeroPose);
}

TEST(Programs, BaseIsLockedDuringAProgramAndAMoveWaitsForItsEnd) {
  StationModel g = gripper();
  make_operational(g);
  ASSERT_FALSE(g.move_base(2.0, 2.0));
  run(g, 10);  // at 2.0
  ASSERT_FALSE(g.run_program(ProgramKind::kRivet, 1));
  EXPECT_EQ(g.run_program(ProgramKind::kGrip, 2), ExceptionCode::kBusy);
  EXPECT_FALSE(g.move_base(0.0, 2.0));  // buffered, as PLCopen's buffered mode
  EXPECT_TRUE(g.move_buffered());
  EXPECT_EQ(g.run_program(ProgramKind::kGrip, 2), ExceptionCode::kBusy);
  for (int i = 0; i < 20; ++i) {
    run(g, 1);
    EXPECT_EQ(g.base_y(), 2.0) << "step " << i;
    EXPECT_EQ(g.base_velocity(), 0.0);
  }
  EXPECT_EQ(g.program(), ProgramKind::kNone);
  EXPECT_EQ(g.target_y(), 0.0);  // the buffered move took over as the program ended
  run(g, 1);
  EXPECT_DOUBLE_EQ(g.base_y(), 1.8);  // and runs from the next step
}

TEST(Programs, StopDropsABufferedMoveAndAWaitingProgram) {
  StationModel g = gripper();
  make_operational(g);
  ASSERT_FALSE(g.run_program(ProgramKind::kGrip, 1));
  ASSERT_FALSE(g.move_base(3.0, 2.0));
  ASSERT_FALSE(g.stop());
  EXPECT_FALSE(g.move_buffered());
  run(g, 20);
  EXPECT_EQ(g.base_y(), 0.0);  // the stop dropped it
  ASSERT_FALSE(g.move_base(3.0, 2.0));
  ASSERT_FALSE(g.run_program(ProgramKind::kGrip, 2));
  EXPECT_TRUE(g.program_waiting());
  ASSERT_FALSE(g.request_state(StationState::kSafe));  // SAFE drops it too
  EXPECT_FALSE(g.program_waiting());
  ASSERT_FALSE(g.request_state(StationState::kOperational));
  run(g, 20);
  EXPECT_EQ(g.program(), ProgramKind::kNone);
}

TEST(Programs, AProgramWaitsForTheBaseAndStartsInThePositionWindow) {
  StationModel g = gripper();
  make_operational(g);
  ASSERT_FALSE(g.move_base(1.0, 2.0));
  // 1.0 m at 0.2 m a step: after 4 steps the base is 0.2 m short, outside the 0.1 m window.
  ASSERT_FALSE(g.run_program(ProgramKind::kGrip, 1));
  EXPECT_TRUE(g.program_waiting());
  EXPECT_EQ(g.move_base(0.5, 2.0), ExceptionCode::kBusy);  // the base is committed to the program
  run(g, 4);
  EXPECT_EQ(g.program(), ProgramKind::kNone);
  EXPECT_TRUE(g.program_waiting());
  run(g, 1);  // lands on 1.0: the program starts in that step, at step 0
  EXPECT_EQ(g.base_y(), 1.0);
  EXPECT_EQ(g.program(), ProgramKind::kGrip);
  EXPECT_EQ(g.program_step(), 0);
  run(g, 1);
  EXPECT_EQ(g.program_step(), 1);
}

TEST(Programs, InsideTheWindowAProgramStartsAtOnceAndTheBaseLandsOnTheTarget) {
  StationModel g = gripper();
  make_operational(g);
  ASSERT_FALSE(g.move_base(0.3, 2.0));
  run(g, 1);  // 0.2, within 0.1 m of 0.3
  ASSERT_FALSE(g.run_program(ProgramKind::kGrip, 1));
  EXPECT_FALSE(g.program_waiting());
  EXPECT_EQ(g.program(), ProgramKind::kGrip);
  EXPECT_EQ(g.base_y(), 0.3);
  EXPECT_FALSE(g.base_moving());
}

TEST(Programs, RoleDecidesWhoDoesWhat) {
  StationModel g = gripper();
  make_operational(g);
  EXPECT_EQ(g.run_program(ProgramKind::kWeld, 1), ExceptionCode::kBadPayload);
  EXPECT_EQ(g.run_program(ProgramKind::kNone, 1), ExceptionCode::kBadPayload);
  StationModel w = welder(2);
  make_operational(w);
  EXPECT_EQ(w.run_program(ProgramKind::kGrip, 1), ExceptionCode::kBadPayload);
  EXPECT_EQ(w.run_program(ProgramKind::kRivet, 1), ExceptionCode::kBadPayload);
  EXPECT_FALSE(w.run_program(ProgramKind::kWeld, 1));
}

TEST(Programs, SafePausesAndOperationalResumes) {
  StationModel w = welder(1);
  make_operational(w);
  ASSERT_FALSE(w.run_program(ProgramKind::kWeld, 5));
  run(w, 5);
  const auto pose = w.joints();
  ASSERT_FALSE(w.request_state(StationState::kSafe));
  run(w, 10);
  EXPECT_EQ(w.program_step(), 5);
  EXPECT_EQ(w.joints(), pose);  // outputs held
  ASSERT_FALSE(w.request_state(StationState::kOperational));
  run(w, 14);
  EXPECT_EQ(w.program(), ProgramKind::kWeld);
  run(w, 1);  // 5 + 15 = 20
  EXPECT_EQ(w.program(), ProgramKind::kNone);
  EXPECT_EQ(w.joints(), kZeroPose);
}

// ---- watchdog and faults -------------------------------------------------------------------------

TEST(Watchdog, SilenceDropsToSafeAfterThreeSteps) {
  StationModel m = gripper();
  make_operational(m);
  EXPECT_EQ(m.watchdog_steps(), 3U);  // 300 ms / 0.1 s
  ASSERT_FALSE(m.move_base(8.0, 2.0));
  m.feed_watchdog();
  m.step();
  m.step();  // two silent steps: still moving
  EXPECT_EQ(m.state(), StationState::kOperational);
  EXPECT_NEAR(m.base_y(), 0.4, 1e-12);
  m.step();  // third: the watchdog trips before any motion
  EXPECT_EQ(m.state(), StationState::kSafe);
  EXPECT_NEAR(m.base_y(), 0.4, 1e-12);
  EXPECT_EQ(m.base_velocity(), 0.0);
  EXPECT_EQ(m.target_y(), m.base_y());
  EXPECT_EQ(m.watchdog_trips(), 1U);
  m.step();
  EXPECT_NEAR(m.base_y(), 0.4, 1e-12);
  // Back to OPERATIONAL, the base does not resume the old move by itself.
  ASSERT_FALSE(m.request_state(StationState::kOperational));
  run(m, 3);
  EXPECT_NEAR(m.base_y(), 0.4, 1e-12);
}

TEST(Watchdog, CatchUpStepsDoNotCountAsSilence) {
  StationModel m = gripper();
  make_operational(m);
  ASSERT_FALSE(m.move_base(8.0, 2.0));
  m.feed_watchdog();
  const std::uint64_t before = m.steps();
  m.step();
  for (int i = 0; i < 10; ++i) m.step(StepTiming::kCatchUp);  // the station's own stall
  m.step();  // two silent steps on time: not yet
  EXPECT_EQ(m.state(), StationState::kOperational);
  EXPECT_EQ(m.catch_up_steps(), 10U);
  EXPECT_EQ(m.steps(), before + 12U);
  EXPECT_NEAR(m.base_y(), 12 * 0.2, 1e-9);  // a catch-up step is a whole step of motion
  m.step();  // the third on time: the master has been silent long enough
  EXPECT_EQ(m.state(), StationState::kSafe);
  EXPECT_EQ(m.watchdog_trips(), 1U);
}

TEST(Watchdog, FedEveryStepNeverTrips) {
  StationModel m = gripper();
  make_operational(m);
  ASSERT_FALSE(m.move_base(8.0, 2.0));
  run(m, 40);  // 8.0 / 0.2
  EXPECT_EQ(m.state(), StationState::kOperational);
  EXPECT_EQ(m.base_y(), 8.0);
  EXPECT_EQ(m.watchdog_trips(), 0U);
}

TEST(Watchdog, OnlyActsInOperational) {
  StationModel m = gripper();
  for (int i = 0; i < 10; ++i) m.step();
  EXPECT_EQ(m.state(), StationState::kInit);
  ASSERT_FALSE(m.request_state(StationState::kSafe));
  for (int i = 0; i < 10; ++i) m.step();
  EXPECT_EQ(m.state(), StationState::kSafe);
  EXPECT_EQ(m.watchdog_trips(), 0U);
}

TEST(Watchdog, TimeoutRoundsUpToWholeSteps) {
  StationConfig c = StationConfig::defaults(StationRole::kGripper, 0);
  c.watchdog = std::chrono::milliseconds(250);
  EXPECT_EQ(StationModel(c).watchdog_steps(), 3U);
  c.watchdog = std::chrono::milliseconds(1000);
  EXPECT_EQ(StationModel(c).watchdog_steps(), 10U);
  c.watchdog = std::chrono::milliseconds(1);
  EXPECT_EQ(StationModel(c).watchdog_steps(), 1U);
}

TEST(Fault, StopsTheBaseAndPausesTheProgram) {
  StationModel m = gripper();
  make_operational(m);
  ASSERT_FALSE(m.move_base(4.0, 2.0));
  run(m, 2);
  m.inject_fault(FaultCode::kServo);
  run(m, 5);
  EXPECT_NEAR(m.base_y(), 0.4, 1e-12);
  EXPECT_EQ(m.base_velocity(), 0.0);
  const auto s = m.state_reply();
  EXPECT_EQ(s.state, StationState::kFault);
  EXPECT_EQ(s.fault, FaultCode::kServo);
  ASSERT_FALSE(m.reset_fault());
  ASSERT_FALSE(m.request_state(StationState::kOperational));
  EXPECT_FALSE(m.move_base(4.0, 2.0));
}

TEST(Advance, WholeStepsOfAccumulatedTime) {
  StationModel m = gripper();
  EXPECT_EQ(m.advance(0.25), 2U);
  EXPECT_EQ(m.advance(0.05), 1U);  // 0.30 in all
  EXPECT_EQ(m.steps(), 3U);
  std::uint64_t n = 0;
  for (int i = 0; i < 10; ++i) n += m.advance(0.01);
  EXPECT_EQ(n, 1U);
  EXPECT_EQ(m.advance(-1.0), 0U);
  EXPECT_EQ(m.advance(std::numeric_limits<double>::infinity()), 0U);
}

TEST(Snapshot, IdentityAndState) {
  StationModel m = welder(4);
  const auto id = m.identity();
  EXPECT_EQ(id.role, StationRole::kWelder);
  EXPECT_EQ(id.station_id, 4);
  EXPECT_EQ(id.track_min, 1.0);
  EXPECT_EQ(id.track_max, 8.0);
  EXPECT_EQ(id.vmax, 3.0);
  EXPECT_EQ(id.home_y, 8.0);
  make_operational(m);
  ASSERT_FALSE(m.move_base(7.4, 3.0));
  run(m, 1);
  const auto s = m.state_reply();
  EXPECT_EQ(s.state, StationState::kOperational);
  EXPECT_NEAR(s.base_y, 7.7, 1e-12);
  EXPECT_EQ(s.base_velocity, -3.0);
  EXPECT_EQ(s.target_y, 7.4);
  EXPECT_EQ(s.station_time_us, 100'000U);
}

}  // namespace
}  // namespace hbeam::station
