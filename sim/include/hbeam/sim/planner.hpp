#pragma once
/// @file The planner: a strong non-learned scheduler. G serves the plates in an order, and each plate
/// has a welder; both are chosen by local search with every candidate simulated in the environment.
/// Welders pre-position at their next plate (or stand just off it while G may still pass it), so G
/// rarely waits. It is the reference for the learners and the daemon's fallback.

#include <array>
#include <cstddef>

#include "hbeam/sim/controller.hpp"

namespace hbeam::sim {

/// One plate of a plan and the welder that serves it.
struct PlanStep {
  int plate = -1;   ///< Plate index in the job.
  int welder = -1;  ///< Agent index of the welder (1..4).
};

/// An order of service: G serves the steps in sequence.
struct Plan {
  std::array<PlanStep, kMaxPlates> steps{};  ///< The steps, in order.
  std::size_t count = 0;                     ///< Number of steps.
};

/// Carries out a plan; holds no search. Used by the planner and by its simulated candidates.
class PlanExecutor {
 public:
  /// Starts following plan.
  void set_plan(const Plan& plan) noexcept { plan_ = plan; }
  /// The plan being followed.
  [[nodiscard]] const Plan& plan() const noexcept { return plan_; }
  /// True when the state no longer follows the plan (a plate served out of order).
  [[nodiscard]] bool diverged(const Job& job, const CellState& state) const noexcept;
  /// Actions that carry out the plan from state.
  void decide(const CellParams& params, const Job& job, const CellState& state,
              Actions& actions) const noexcept;

 private:
  Plan plan_;
};

/// Search settings of the planner.
struct PlannerOptions {
  int max_evaluations = 400;  ///< Candidate plans simulated per (re)plan at most.
};

/// The planner.
class Planner final : public Controller {
 public:
  /// A planner with the given search settings.
  explicit Planner(PlannerOptions options = {}) : options_(options) {}
  /// "planner".
  [[nodiscard]] std::string name() const override { return "planner"; }
  /// Plans the job from state.
  void reset(const CellParams& params, const Job& job, const CellState& state) override;
  /// Keeps the plan while it still holds for state (no plate done or started off it): the search runs
  /// again only when it diverged, as in decide().
  void resync(const CellParams& params, const Job& job, const CellState& state) override;
  /// Follows the plan; replans (bounded search) when the state has left it.
  void decide(const CellParams& params, const Job& job, const CellState& state,
              Actions& actions) noexcept override;

  /// Searches a plan for the rest of the job from state; returns it and its simulated makespan.
  [[nodiscard]] Plan search(const CellParams& params, const Job& job, const CellState& state,
                            int* makespan = nullptr) const;
  /// The plan being followed.
  [[nodiscard]] const Plan& plan() const noexcept { return executor_.plan(); }

 private:
  PlannerOptions options_;
  PlanExecutor executor_;
  bool has_plan_ = false;  // reset() has planned a job
};

}  // namespace hbeam::sim
