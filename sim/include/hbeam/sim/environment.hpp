#pragma once
/// @file The multi-agent work cell environment of the paper's section 3.2, as workcell.md fixes it.

#include <array>
#include <span>

#include "hbeam/sim/cell_params.hpp"
#include "hbeam/sim/cell_rules.hpp"
#include "hbeam/sim/cell_state.hpp"
#include "hbeam/sim/job.hpp"

namespace hbeam::sim {

/// What one step returns.
struct StepResult {
  std::array<double, kAgentCount> rewards{};  ///< Each agent's shaping gamma * Phi' - Phi (+ weld bonus).
  double team_reward = 0.0;                   ///< Shared reward: sum of rewards less the team penalties.
  bool done = false;                          ///< The episode ended at this step.
};

/// Outcome of an episode.
struct EpisodeResult {
  bool success = false;         ///< All plates done and all robots home within the step limit.
  bool collision = false;       ///< Ended by a collision of track mates.
  bool timeout = false;         ///< Ended by the step limit.
  int makespan_steps = 0;       ///< Step at which the last robot was home (steps taken if failed).
  double makespan_seconds = 0;  ///< makespan_steps * dt.
  int lb_steps = 0;             ///< The job's lower bound.
  int wait_steps = 0;           ///< Robot waiting time (spec definition).
  int plates_done = 0;          ///< Plates finished.
};

/// The environment: steps a CellState by the cell's rules. Copying it is cheap and allocation-free,
/// which lookahead and the planner's search rely on.
class Environment {
 public:
  /// An environment with validated parameters; throws ConfigError when they are bad.
  explicit Environment(const CellParams& params = {});

  /// Starts a job; throws std::invalid_argument when check_job refuses it.
  void reset(const Job& job);
  /// Continues from a given state of a job (lookahead from live data); throws on an invalid job.
  void restore(const Job& job, const CellState& state);

  /// Advances one timestep. Actions of masked agents are ignored. After the end, returns zeros.
  StepResult step(const Actions& actions) noexcept;

  /// Parameters.
  [[nodiscard]] const CellParams& params() const noexcept { return params_; }
  /// The job.
  [[nodiscard]] const Job& job() const noexcept { return job_; }
  /// The current state.
  [[nodiscard]] const CellState& state() const noexcept { return state_; }
  /// True once the episode is over.
  [[nodiscard]] bool done() const noexcept { return state_.done; }
  /// The job's lower bound.
  [[nodiscard]] int lower_bound() const noexcept { return lb_steps_; }
  /// Each agent's shaping potential Phi of the current state (<= 0; 0 once no plate is pending).
  [[nodiscard]] const std::array<double, kAgentCount>& potential() const noexcept { return potential_; }

  /// 1 for agents whose next action counts, 0 on their invalid timesteps.
  [[nodiscard]] std::array<float, kAgentCount> active_mask() const noexcept;
  /// Agent's local observation (observation_size(agent) floats).
  void observe(std::size_t agent, std::span<float> out) const noexcept;
  /// The critic's global state (kGlobalStateSize floats).
  void global_state(std::span<float> out) const noexcept;

  /// The episode's outcome so far (final once done()).
  [[nodiscard]] EpisodeResult result() const noexcept;

 private:
  void move_agents(const Actions& actions) noexcept;
  void advance_phases() noexcept;
  void count_waiting() noexcept;
  [[nodiscard]] std::array<double, kAgentCount> compute_potential() const noexcept;
  [[nodiscard]] StepResult rewards() const noexcept;

  CellParams params_;
  Job job_;
  CellState state_;
  int lb_steps_ = 0;
  std::array<double, kAgentCount> potential_{};       // Phi of state_.
  std::array<double, kAgentCount> prev_potential_{};  // Phi of the state before the last step.
};

}  // namespace hbeam::sim
