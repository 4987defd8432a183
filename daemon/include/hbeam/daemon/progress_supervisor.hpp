#pragma once
/// @file Whether a running job keeps pace, without I/O: a station that follows none of the plan's
/// recent states (the plan waits, then re-bases, then the cell stops naming it), and a cell that
/// makes no progress while it could (no plate started or done well past when the lookahead expected
/// one, or for kStallLimit steps at all). It names what it found; the cell logs it, falls back to
/// the planner or stops.
///
/// Lifecycle, one per job: begin() when the plan starts (or goes on after a pause or a restart) ->
/// observe() every control step, on_plate_event() for each confirmed plate event, on_prediction()
/// for each lookahead answer taken, restart_count() after the planner took over.

#include <cstdint>
#include <string>

#include "hbeam/daemon/production_cycle.hpp"

namespace hbeam::daemon {

/// What the supervision found in one control step.
struct Supervision {
  /// What the cell must do.
  enum class Verdict : std::uint8_t {
    kOnPace,        ///< nothing
    kWaitBegins,    ///< a station follows no recent plan state: the plan waits for it (say so once)
    kResync,        ///< still lost the step after: re-base the plan on the stations (once per wait)
    kWaiting,       ///< still waiting, within the limit
    kNotFollowing,  ///< waited past the limit: stop the cell, naming the station
    kStalled,       ///< no plate event for too long: the planner takes over, or the cell stops
  };
  Verdict verdict = Verdict::kOnPace;  ///< the finding
  int lost_steps = 0;                  ///< consecutive steps the plan waited (the lost verdicts)
  int since_event = 0;                 ///< job steps since the last plate event (kStalled)
  int expected_by = -1;  ///< plan step the lookahead expected an event by, when that made it late (kStalled)
  std::uint64_t held = 0;     ///< steps since the last plate event in which the policy waited for a trailing station
  std::uint64_t waiting = 0;  ///< steps since the last plate event in which the plan did not advance

  /// For kStalled: "no plate started or done for N steps (the lookahead expected one by plan step M)".
  [[nodiscard]] std::string stall_reason() const;
};

/// The pace checks of one job.
class ProgressSupervisor {
 public:
  /// Steps a station may follow no plan state (2 s of cell time), besides the travel a re-base needs.
  static constexpr int kLostLimit = 20;
  /// Plan steps past the lookahead's expected plate event before the cell counts as stalled.
  static constexpr int kStallMargin = 50;
  /// Job steps without a plate event that count as a stall whatever was predicted.
  static constexpr int kStallLimit = 400;

  /// The plan starts (or goes on) at job_step; next_event_step is the plan step the start
  /// prediction expects the first plate event by (-1: none expected).
  void begin(int job_step, int next_event_step) noexcept;
  /// A plate event confirmed at job_step; newest_tag is the newest lookahead asked for so far (an
  /// answer to it or an older one may expect this very event).
  void on_plate_event(int job_step, std::uint64_t newest_tag) noexcept;
  /// A lookahead answer (asked as tag) expects the next plate event by plan step next_event_step
  /// (-1: none). The earliest expectation since the last event stands: a later lookahead from a plan
  /// that stood still expects it later again, and would hide the stall.
  void on_prediction(std::uint64_t tag, int next_event_step) noexcept;
  /// The planner took over at job_step: counts afresh, expecting nothing until it predicts.
  void restart_count(int job_step) noexcept;
  /// One control step at job_step (before it is counted) in which the cycle did step with the plan
  /// at plan_step; travel_steps is what the last re-base's stations need to reach their places.
  [[nodiscard]] Supervision observe(int job_step, const CycleStep& step, int plan_step, int travel_steps) noexcept;

  /// The plan step a plate event is expected by, or -1.
  [[nodiscard]] int next_event_expected() const noexcept { return next_event_step_; }
  /// Job step of the last plate event (or of begin()).
  [[nodiscard]] int last_event_step() const noexcept { return last_event_step_; }

 private:
  int last_event_step_ = 0;
  int next_event_step_ = -1;
  std::uint64_t tag_at_event_ = 0;
  int lost_steps_ = 0;
  std::uint64_t held_ = 0;
  std::uint64_t waiting_ = 0;
};

}  // namespace hbeam::daemon
