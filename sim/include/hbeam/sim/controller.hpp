#pragma once
/// @file The interface every scheduler implements, learned or not.

#include <string>

#include "hbeam/sim/cell_params.hpp"
#include "hbeam/sim/cell_state.hpp"
#include "hbeam/sim/environment.hpp"
#include "hbeam/sim/job.hpp"

namespace hbeam::sim {

/// A scheduler: decides the five bases' actions each step from the cell's state.
class Controller {
 public:
  virtual ~Controller() = default;
  /// Short name for tables and logs.
  [[nodiscard]] virtual std::string name() const = 0;
  /// Called once before a job's first step (and after a restart from a saved state).
  virtual void reset(const CellParams& params, const Job& job, const CellState& state) = 0;
  /// Called when the job goes on from a state the controller did not lead to (the live cell's stations
  /// stopped a while and the plan was re-based on them): by default a reset; a controller whose plan
  /// still holds may keep it and spare the work.
  virtual void resync(const CellParams& params, const Job& job, const CellState& state) { reset(params, job, state); }
  /// The actions for the next step. Must not throw: on trouble it returns safe actions (zeros).
  virtual void decide(const CellParams& params, const Job& job, const CellState& state,
                      Actions& actions) noexcept = 0;
};

/// Runs one job to its end with a controller and returns the outcome; when team_return is given, it
/// receives the episode's summed team reward.
[[nodiscard]] EpisodeResult run_episode(Environment& env, Controller& controller, const Job& job,
                                        double* team_return = nullptr);

}  // namespace hbeam::sim

namespace hbeam::sim {

/// The action that moves agent from y towards target as far as one step allows.
[[nodiscard]] double action_towards(const CellParams& params, std::size_t agent, double y,
                                    double target) noexcept;

/// Adjusts welder actions so that no track's separation falls under d_safe over the step (from where
/// each mate is to where the other goes, and after it), counting the snap to a pending plate a welder
/// may make on arrival. On each side the welder named in
/// priority[side] keeps its motion where it can; its mate gives way. Returns false if a side could not
/// be made safe (only possible when it is unsafe already).
bool keep_track_separation(const CellParams& params, const Job& job, const CellState& state, Actions& actions,
                           const std::array<std::size_t, 2>& priority) noexcept;

/// The separation guard with priority to the welder of each track nearer G, or to its mate if only the
/// mate may weld that beam's plate nearest a carrying G: the shield every learned scheduler's actions
/// pass, in training and in use.
bool shield_actions(const CellParams& params, const Job& job, const CellState& state, Actions& actions) noexcept;

}  // namespace hbeam::sim
