#include "hbeam/daemon/safety_guard.hpp"

#include <algorithm>

#include "hbeam/sim/cell_rules.hpp"

namespace hbeam::daemon {

namespace p = hbeam::protocol;

SafetyGuard::SafetyGuard(const sim::CellParams& params, const std::array<std::string, sim::kAgentCount>& names)
    : params_(params), names_(names) {}

std::optional<SafetyViolation> SafetyGuard::check_reads(const std::array<p::StateReply, sim::kAgentCount>& live,
                                                        const std::array<bool, sim::kAgentCount>& read) const {
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
    if (read[i] && live[i].state == p::StationState::kFault)
      return SafetyViolation{"station_fault", names_[i] + ": " + std::string(p::to_string(live[i].fault))};
  }
  for (int side = 0; side < 2; ++side) {
    const std::size_t low = sim::low_welder(side);
    if (!read[low] || !read[low + 1]) continue;
    sim::CellState measured;
    measured.y[low] = live[low].base_y;
    measured.y[low + 1] = live[low + 1].base_y;
    // The other track's welders at its ends: only this track is judged.
    measured.y[sim::low_welder(1 - side)] = 0.0;
    measured.y[sim::low_welder(1 - side) + 1] = params_.beam_length;
    if (sim::has_collision(params_, measured))
      return SafetyViolation{"separation", "measured track separation under d_safe on the " +
                                               std::string(side == 0 ? "left" : "right") + " track (" +
                                               std::to_string(sim::track_separation(measured, side)) + " m)"};
  }
  return std::nullopt;
}

TransitCheck SafetyGuard::hold_in_transit(const std::array<p::StateReply, sim::kAgentCount>& live,
                                          MoveTargets& targets) const {
  TransitCheck out;
  for (int side = 0; side < 2; ++side) {
    const std::size_t low = sim::low_welder(side);
    const std::size_t high = low + 1;
    auto envelope_collides = [&] {
      sim::CellState e;
      const auto& l = live[low];
      const auto& h = live[high];
      e.y[low] = std::max({l.base_y, l.target_y, targets[low].value_or(l.base_y)});
      e.y[high] = std::min({h.base_y, h.target_y, targets[high].value_or(h.base_y)});
      e.y[sim::low_welder(1 - side)] = 0.0;
      e.y[sim::low_welder(1 - side) + 1] = params_.beam_length;
      return sim::has_collision(params_, e);
    };
    if (!envelope_collides()) continue;
    ++out.holds;
    if (targets[low] && *targets[low] > live[low].base_y) targets[low].reset();
    if (envelope_collides() && targets[high] && *targets[high] < live[high].base_y) targets[high].reset();
    if (envelope_collides()) {
      targets[low].reset();
      targets[high].reset();
      out.stop[low] = true;
      out.stop[high] = true;
    }
  }
  return out;
}

}  // namespace hbeam::daemon
