#include "hbeam/station/arm_trajectory.hpp"

#include <cmath>

namespace hbeam::station {
namespace {

using protocol::JointArray;
using protocol::ProgramKind;

// A teach point and its share of the program's duration.
struct TeachPoint {
  JointArray pose;
  int weight;
};

// Teach points, rad. Grip: approach the plate stack, descend, close (hold), lift, retract.
constexpr JointArray kGripApproach{0.0, -0.6, 1.2, 0.0, 0.9, 0.0};
constexpr JointArray kGripDown{0.0, -0.9, 1.5, 0.0, 1.0, 0.0};
constexpr std::array<TeachPoint, 5> kGrip{
    {{kGripApproach, 3}, {kGripDown, 2}, {kGripDown, 1}, {kGripApproach, 2}, {kZeroPose, 2}}};
// Rivet: swing the plate to the beam, press it on, hold while riveting, back off, retract.
constexpr JointArray kRivetApproach{0.8, -0.5, 1.0, 0.0, 0.6, 0.0};
constexpr JointArray kRivetPress{0.8, -0.7, 1.3, 0.0, 0.7, 0.0};
constexpr std::array<TeachPoint, 5> kRivet{
    {{kRivetApproach, 5}, {kRivetPress, 3}, {kRivetPress, 6}, {kRivetApproach, 3}, {kZeroPose, 3}}};
// Weld: reach the seam start, travel the seam to its end, retract.
constexpr JointArray kWeldStart{0.4, -0.4, 0.9, 0.3, 0.8, -0.5};
constexpr JointArray kWeldEnd{-0.4, -0.4, 0.9, -0.3, 0.8, 0.5};
constexpr std::array<TeachPoint, 3> kWeld{{{kWeldStart, 5}, {kWeldEnd, 10}, {kZeroPose, 5}}};

}  // namespace

double quintic_blend(double t) noexcept {
  if (t <= 0.0) return 0.0;
  if (t >= 1.0) return 1.0;
  return t * t * t * (10.0 + t * (-15.0 + 6.0 * t));
}

ArmTrajectory::ArmTrajectory(ProgramKind kind, std::uint16_t total_steps) noexcept {
  std::span<const TeachPoint> points;
  switch (kind) {
    case ProgramKind::kGrip:
      points = kGrip;
      break;
    case ProgramKind::kRivet:
      points = kRivet;
      break;
    case ProgramKind::kWeld:
      points = kWeld;
      break;
    case ProgramKind::kNone:
      return;
  }
  if (total_steps == 0) return;
  total_ = total_steps;
  int weight_sum = 0;
  for (const TeachPoint& p : points) weight_sum += p.weight;
  // Segment boundaries at round(total * cumulative weight / sum): the durations add up to total exactly.
  int cumulative = 0;
  JointArray from = kZeroPose;
  std::uint16_t begin = 0;
  for (const TeachPoint& p : points) {
    cumulative += p.weight;
    const auto end = static_cast<std::uint16_t>(
        std::lround(static_cast<double>(total_steps) * cumulative / static_cast<double>(weight_sum)));
    segments_[count_++] = Segment{from, p.pose, begin, end};
    from = p.pose;
    begin = end;
  }
}

JointArray ArmTrajectory::at(std::uint16_t step) const noexcept {
  if (count_ == 0 || step == 0) return kZeroPose;
  if (step >= total_) return segments_[count_ - 1].to;
  for (std::size_t k = 0; k < count_; ++k) {
    const Segment& s = segments_[k];
    if (step > s.end) continue;
    // begin < step <= end here (empty segments, begin == end, are passed over by the test above).
    const double t = static_cast<double>(step - s.begin) / static_cast<double>(s.end - s.begin);
    const double b = quintic_blend(t);
    JointArray q{};
    for (std::size_t j = 0; j < q.size(); ++j) q[j] = s.from[j] + (s.to[j] - s.from[j]) * b;
    return q;
  }
  return segments_[count_ - 1].to;
}

}  // namespace hbeam::station
