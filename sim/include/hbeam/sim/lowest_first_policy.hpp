#pragma once
/// @file A decentralised rule that needs only what each agent observes: G serves the nearest pending
/// plate (from home, the lowest), and every welder waits in advance at the lowest pending plate of its
/// beam that it may serve. Since G always goes out to the lowest plate, a welder is usually there first.
/// It is the teacher the learners are warm-started from (hbeam-train --imitate).

#include "hbeam/sim/controller.hpp"

namespace hbeam::sim {

/// The lowest-first rule: holds no memory, so the action is a function of the step's state alone.
class LowestFirstPolicy final : public Controller {
 public:
  /// "lowest-first".
  [[nodiscard]] std::string name() const override { return "lowest-first"; }
  /// Nothing to forget.
  void reset(const CellParams& params, const Job& job, const CellState& state) override;
  /// G to the nearest pending plate; each welder to the lowest pending plate its beam holds for it.
  void decide(const CellParams& params, const Job& job, const CellState& state,
              Actions& actions) noexcept override;
};

/// The y a free welder waits at under the lowest-first rule: the lowest pending plate of its beam
/// when it is the welder to serve it (low welder unless out of its reach), else out of the way.
[[nodiscard]] double lowest_first_welder_target(const CellParams& params, const Job& job,
                                                const CellState& state, std::size_t agent) noexcept;

}  // namespace hbeam::sim
