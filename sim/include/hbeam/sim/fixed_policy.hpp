#pragma once
/// @file The rule the cell ran before (the paper's section 5.4): G serves the nearest pending plate and,
/// once there, calls the nearest free welder on that side.

#include "hbeam/sim/controller.hpp"

namespace hbeam::sim {

/// The fixed policy: a yardstick, never collides.
class FixedPolicy final : public Controller {
 public:
  /// "fixed".
  [[nodiscard]] std::string name() const override { return "fixed"; }
  /// Forgets the current target and call.
  void reset(const CellParams& params, const Job& job, const CellState& state) override;
  /// G to the nearest pending plate; on arrival the nearest free welder there; its mate yields.
  void decide(const CellParams& params, const Job& job, const CellState& state,
              Actions& actions) noexcept override;

 private:
  int target_plate_ = -1;
  int called_welder_ = -1;
};

}  // namespace hbeam::sim
