#pragma once
/// @file The job's production cycle on the live cell, without I/O: the daemon steps sim's own
/// Environment as the plan and the stations follow it. Each control step the cycle checks the last
/// reads against the plan's recent states (a station may trail it by a step or two), takes one plan
/// step with the controller when they keep up, and returns the commands for it and the production
/// events the stations have confirmed. So the snap, the separation rule, the program lengths and the
/// arrivals are sim's, applied the same way, and the live makespan is the simulator's.

#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>

#include "hbeam/protocol/codes.hpp"
#include "hbeam/sim/cell_params.hpp"
#include "hbeam/sim/cell_state.hpp"
#include "hbeam/sim/controller.hpp"
#include "hbeam/sim/environment.hpp"
#include "hbeam/sim/job.hpp"

namespace hbeam::daemon {

/// What a station reported at the last read, as the cycle needs it.
struct StationView {
  double y = 0.0;                                               ///< base y, m
  double target_y = 0.0;                                        ///< base target, m
  protocol::ProgramKind program = protocol::ProgramKind::kNone;  ///< running program
  std::uint16_t program_step = 0;                               ///< its steps done
};

/// The commands for one station in one step.
struct StationIntent {
  std::optional<double> move_to;                   ///< base target to command (when it differs from the read one)
  std::optional<protocol::ProgramKind> program;    ///< a program to start (once per program)
  std::uint32_t plate_id = 0;                      ///< the program's plate id (index + 1; grips count)
};

/// A production event, released once every station has reached the plan step it happened in.
struct CycleEvent {
  /// What happened.
  enum class Kind : std::uint8_t { kPlateStart, kPlateDone, kJobDone };
  Kind kind = Kind::kPlateStart;  ///< the event
  int plate = -1;                 ///< plate index (plate events)
  int welder = -1;                ///< welder agent index (plate events)
  int plan_step = 0;              ///< the plan step it happened in
};

/// The outcome of one control step.
struct CycleStep {
  std::array<StationIntent, sim::kAgentCount> intents{};  ///< commands to send
  std::array<CycleEvent, 4> events{};                     ///< confirmed events, the first event_count
  std::size_t event_count = 0;                            ///< how many events
  bool advanced = false;   ///< the plan took a step
  bool held = false;       ///< a step in which the policy's agents waited for a trailing station
  bool collision = false;  ///< the plan's step would collide: not taken, nothing commanded
  int lag = 0;             ///< plan steps the slowest station trails
  int caught_up = 0;       ///< steps the plan took to catch up with the stations' clock
  int lost_agent = -1;     ///< a station that matches none of the plan's recent states, or -1
};

/// The plan and the stations' progress along it. Use it from one thread.
class ProductionCycle {
 public:
  /// Plan steps a station the policy moves may trail before the policy's agents wait for it.
  static constexpr int kMaxLag = 2;
  /// Steps a station's program may lead the plan's count of it.
  static constexpr int kProgramLead = 5;
  /// Plan states kept to match reads against.
  static constexpr std::size_t kHistory = 6;

  /// A cycle for job from state (validated by the Environment: throws std::invalid_argument).
  ProductionCycle(const sim::CellParams& params, const sim::Job& job, const sim::CellState& start);

  /// Follows the stations' clock: elapsed station steps passed since the last call. The plan first
  /// takes the elapsed - 1 steps the cell ran without new commands (the policy's agents still), then
  /// matches the reads and takes this step: with controller when the stations keep up, with the
  /// policy's agents still when one trails by kMaxLag, none when one is lost or no station step
  /// passed. Returns the commands and the confirmed events.
  [[nodiscard]] CycleStep step(const std::array<StationView, sim::kAgentCount>& live, sim::Controller& controller,
                               int elapsed = 1) noexcept;
  /// A station refused the program sent to agent: it is sent again at the next step.
  void forget_sent(std::size_t agent) noexcept;
  /// A station was busy for the program sent to agent: sent again once it shows none, early in the
  /// phase (a program lasts longer than any lead, so it cannot have run already).
  void retry_when_idle(std::size_t agent) noexcept;
  /// Re-bases the plan on the stations after a stop, a pause or a station restart: positions from the
  /// reads; a program the plan expects but a station no longer runs starts again.
  void resync(const std::array<StationView, sim::kAgentCount>& live) noexcept;

  /// The plan's current state (what the controller and the lookahead see).
  [[nodiscard]] const sim::CellState& state() const noexcept { return env_.state(); }
  /// The job.
  [[nodiscard]] const sim::Job& job() const noexcept { return env_.job(); }
  /// True when the plan is over and every station has confirmed its last state.
  [[nodiscard]] bool finished() const noexcept { return finished_; }
  /// Steps the last resync's stations need to reach their plan positions (0 once they match).
  [[nodiscard]] int resync_travel_steps() const noexcept { return travel_steps_; }
  /// Plan steps taken.
  [[nodiscard]] int plan_step() const noexcept { return env_.state().step; }

  /// The program agent runs in state s and its step (kNone and 0 when none); public for tests.
  [[nodiscard]] static std::pair<protocol::ProgramKind, int> expected_program(const sim::CellParams& params,
                                                                              const sim::CellState& s,
                                                                              std::size_t agent) noexcept;

 private:
  [[nodiscard]] bool matches(const sim::CellState& s, std::size_t agent, const StationView& v) const noexcept;
  void queue_events(const sim::CellState& before, const sim::CellState& after) noexcept;
  void plan_intents(const std::array<StationView, sim::kAgentCount>& live, CycleStep& out) noexcept;
  [[nodiscard]] bool take_step(const sim::Actions& actions) noexcept;

  sim::CellParams params_;
  sim::Environment env_;
  std::array<sim::CellState, kHistory> history_{};  // ring: history_[step % kHistory]
  int oldest_ = 0;                                  // the oldest plan step history_ holds
  std::array<CycleEvent, 16> pending_{};            // events not yet confirmed, in plan order
  std::size_t pending_count_ = 0;
  std::array<bool, sim::kAgentCount> excused_{};  // resync: runs its own program to its end
  int travel_steps_ = 0;
  std::array<int, sim::kAgentCount> sent_phase_{-1, -1, -1, -1, -1};
  std::array<bool, sim::kAgentCount> retry_idle_{};  // plan step a sent program's phase began
  bool finished_ = false;
};

}  // namespace hbeam::daemon
