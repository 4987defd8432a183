#pragma once
// The six-axis arm's teach programs: quintic blends between teach points, from and back to zero pose.

#include <array>
#include <cstddef>
#include <cstdint>

#include "hbeam/protocol/codes.hpp"
#include "hbeam/protocol/messages.hpp"

namespace hbeam::station {

/// Symmetric joint limits, rad: |q_i| <= kJointLimits[i] (170, 120, 150, 190, 120, 360 degrees).
inline constexpr protocol::JointArray kJointLimits{2.9670597283903604, 2.0943951023931957, 2.6179938779914944,
                                                   3.3161255787892263, 2.0943951023931957, 6.283185307179586};

/// The arm's zero pose (all joints 0): its pose whenever no program runs.
inline constexpr protocol::JointArray kZeroPose{};

/// Quintic smoothstep s(t) = 10t^3 - 15t^4 + 6t^5 on [0, 1]: zero velocity and acceleration at both ends.
[[nodiscard]] double quintic_blend(double t) noexcept;

/// A joint trajectory through a program's teach points, sampled at whole steps 0..total_steps.
/// Starts and ends at kZeroPose; stays inside kJointLimits (each blend stays between its two points).
class ArmTrajectory {
 public:
  /// Most segments a program has.
  static constexpr std::size_t kMaxSegments = 6;

  /// An empty trajectory: zero pose, zero steps.
  ArmTrajectory() noexcept = default;
  /// The teach program `kind` stretched over total_steps (>= 1); kNone gives an empty trajectory.
  ArmTrajectory(protocol::ProgramKind kind, std::uint16_t total_steps) noexcept;

  /// Pose after `step` steps; step is clamped to [0, total_steps()]; at total_steps() it is kZeroPose.
  [[nodiscard]] protocol::JointArray at(std::uint16_t step) const noexcept;
  /// Duration in steps.
  [[nodiscard]] std::uint16_t total_steps() const noexcept { return total_; }

 private:
  struct Segment {
    protocol::JointArray from{};
    protocol::JointArray to{};
    std::uint16_t begin = 0;  // step at which the segment starts
    std::uint16_t end = 0;    // step at which it reaches `to`
  };
  std::array<Segment, kMaxSegments> segments_{};
  std::size_t count_ = 0;
  std::uint16_t total_ = 0;
};

}  // namespace hbeam::station
