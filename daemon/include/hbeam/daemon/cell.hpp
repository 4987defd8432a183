#pragma once
/// @file The cell: the coordinator of the control loop. Each step it reads the stations (StationBank),
/// checks them (SafetyGuard), steps the job's plan (ProductionCycle, sim's Environment) with the
/// controller deciding (ControllerSelector), sends what the plan asks and carries out the operator's
/// commands; the job is an ActiveJob, and JobJournal writes what happens to the record, the log and
/// the events. Everything runs on one io_context thread, which owns all of this state; the lookahead
/// runs on its own worker.

#include "hbeam/daemon/station_bank.hpp"  // first: Asio headers

#include <array>
#include <cstdint>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "hbeam/daemon/active_job.hpp"
#include "hbeam/daemon/cell_counters.hpp"
#include "hbeam/daemon/controller_selector.hpp"
#include "hbeam/daemon/job_journal.hpp"
#include "hbeam/daemon/daemon_config.hpp"
#include "hbeam/daemon/lookahead_worker.hpp"
#include "hbeam/daemon/station_clock.hpp"
#include "hbeam/daemon/production_record.hpp"
#include "hbeam/daemon/prometheus.hpp"
#include "hbeam/daemon/safety_guard.hpp"
#include "hbeam/daemon/step_phase.hpp"
#include "hbeam/sim/cell_rules.hpp"

namespace hbeam::daemon {

/// Reply to a control command: ok with a result, or an error message.
struct CommandReply {
  bool ok = false;            ///< the command was carried out
  nlohmann::json result;      ///< the result (ok) or null
  std::string error;          ///< why not (not ok)
  /// A success.
  [[nodiscard]] static CommandReply success(nlohmann::json r = nlohmann::json::object()) {
    return {true, std::move(r), {}};
  }
  /// A refusal.
  [[nodiscard]] static CommandReply failure(std::string e) { return {false, nullptr, std::move(e)}; }
};

/// The cell. Use it only from its io_context's thread.
class Cell {
 public:
  /// Cell mode as status reports it.
  enum class Mode { kIdle, kRunning, kPaused, kFault };
  /// Receives events (plate done, fault, job done...) as JSON objects.
  using EventSink = JobJournal::EventSink;

  /// A cell whose stations are at endpoints (G, W1..W4), recording into record. Loads the model when
  /// config.model is set; when it cannot be used the planner decides (logged). Nothing runs before start().
  Cell(boost::asio::io_context& io, const DaemonConfig& config,
       const std::array<boost::asio::ip::tcp::endpoint, sim::kAgentCount>& endpoints, ProductionRecord& record);
  ~Cell();
  Cell(const Cell&) = delete;
  Cell& operator=(const Cell&) = delete;

  /// Connects the links, starts the control loop and resumes an unfinished job from the record.
  void start();
  /// Stops the loop, sends stop and SAFE to every station, then calls done (within the deadlines).
  void shutdown(std::function<void()> done);
  /// Sets the event sink.
  void set_event_sink(EventSink sink) { journal_.set_sink(std::move(sink)); }

  /// Starts a job (checked against the cell's rules); refused while one is active.
  [[nodiscard]] CommandReply start_job(const sim::Job& job, std::optional<std::uint64_t> seed);
  /// Pauses a running job: motion stops, stations SAFE.
  [[nodiscard]] CommandReply pause();
  /// Resumes a paused job (also after reset and after a restart). Refused while a link is down or a
  /// station is not ready.
  [[nodiscard]] CommandReply resume();
  /// Emergency stop: stop to every station and a latched fault.
  [[nodiscard]] CommandReply estop(const std::string& reason);
  /// Clears a latched fault (stations' faults too); the job stays paused until resume. Refused while a
  /// link is down.
  [[nodiscard]] CommandReply reset();

  /// The status object: mode, fault, job progress and ETA (with each plate's y, side and status), robots,
  /// latency, and the cell's beam_length (m) and dt (s) for drawing.
  [[nodiscard]] nlohmann::json status() const;
  /// Counters of the loop and the links (with frames sent, received and rejected by reason), faults by kind.
  [[nodiscard]] nlohmann::json metrics() const;
  /// The control thread's SCHED_FIFO priority (0: none), for metrics.
  void note_loop_priority(int priority) noexcept { loop_priority_ = priority; }
  /// The newest jobs of the record.
  [[nodiscard]] nlohmann::json history(int limit);

  /// The cell's parameters.
  [[nodiscard]] const sim::CellParams& params() const noexcept { return config_.cell; }
  /// Current mode.
  [[nodiscard]] Mode mode() const noexcept { return mode_; }
  /// Name of the controller deciding the cell ("planner", "rmappo"...).
  [[nodiscard]] std::string controller_name() const;
  /// Latches a fault from outside (a twin's collision-risk alert).
  void external_alert(const std::string& source, const std::string& message);

  /// Latest telemetry-worthy view: each robot's y and joints.
  struct RobotView {
    double y = 0.0;                   ///< base y, m
    protocol::JointArray joints{};    ///< joints, rad
    protocol::StationState state = protocol::StationState::kInit;  ///< station state
    bool link_up = false;             ///< link up
    double target_y = 0.0;            ///< where the base is going, m
    protocol::ProgramKind program = protocol::ProgramKind::kNone;  ///< program running
  };
  /// The robots as last read.
  [[nodiscard]] std::array<RobotView, sim::kAgentCount> robots() const;
  /// The active job's progress, all zero without one (for samples that must not allocate).
  using JobProgress = daemon::JobProgress;
  /// The active job's progress.
  [[nodiscard]] JobProgress job_progress() const noexcept;
  /// The latched fault ({"id", "code", "message"}), or null.
  [[nodiscard]] const nlohmann::json& fault() const noexcept { return fault_; }
  /// The last finished job as status reports it ({"id", "status", "makespan_steps", ...}), or null.
  [[nodiscard]] const nlohmann::json& last_job() const noexcept { return last_job_; }
  /// The recent control step latency (quantiles of the last steps; sorts a copy: not every step).
  [[nodiscard]] LatencyRing::Summary step_latency() const { return latency_.step.summary(); }
  /// Wall time of one full control step: the five reads, then the decision and the dispatch.
  struct StepTiming {
    std::uint32_t read_us = 0;    ///< the five state reads, first sent to last answered
    std::uint32_t decide_us = 0;  ///< production cycle, observations, policy, shield and dispatch
    std::uint32_t step_us = 0;    ///< from the first read sent to the last command queued
  };
  /// Called after every step that decided and dispatched (benchmarks); set before start().
  void set_step_observer(std::function<void(const StepTiming&)> observer) { step_observer_ = std::move(observer); }
  /// The timing of the last step that decided and dispatched (zeros before the first).
  [[nodiscard]] StepTiming last_step() const noexcept { return last_step_; }
  /// Latency histograms of every step and station request since start (for /metrics).
  [[nodiscard]] const prometheus::CellHistograms& histograms() const noexcept { return histograms_; }
  /// Control steps run (cell time = steps * dt).
  [[nodiscard]] std::uint64_t loop_steps() const noexcept { return counters_.loop_steps; }

 private:
  void tick();
  void schedule_tick();
  void on_reads_done();
  void advance_job();
  [[nodiscard]] StationTimes station_times() const;  // each station's time at the last read
  void record_step_timing(std::chrono::steady_clock::time_point decide_start);
  void begin_plan(const Prediction& prediction);
  void on_event(const CycleEvent& event);
  void supervise(const CycleStep& step);
  void fall_back(const std::string& reason);
  void finish_job(bool success);
  void dispatch(const std::array<StationIntent, sim::kAgentCount>& intents);
  void start_program(std::size_t agent, protocol::ProgramKind kind, std::uint32_t plate_id);
  void latch_fault(const std::string& code, const std::string& message);
  void on_link_up(std::size_t i, const protocol::StateReply& st, bool restarted);
  void on_link_down(std::size_t i, std::error_code ec);
  void request_lookahead(bool at_start);
  void on_lookahead(const LookaheadResult& result);
  [[nodiscard]] sim::CellState start_state() const;

  boost::asio::io_context& io_;
  DaemonConfig config_;
  ProductionRecord& record_;
  prometheus::CellHistograms histograms_;  // before bank_: its links observe into it
  StationBank bank_;
  SafetyGuard guard_;
  ControllerSelector controllers_;
  boost::asio::steady_timer timer_;
  std::chrono::steady_clock::time_point next_tick_{};
  StepPhase phase_;  // where the stations' steps fall: each tick reads just after them

  Mode mode_ = Mode::kIdle;
  Mode mode_before_fault_ = Mode::kIdle;
  nlohmann::json fault_ = nullptr;
  std::optional<ActiveJob> job_;
  std::uint64_t job_generation_ = 0;
  nlohmann::json last_job_ = nullptr;

  StationClock clock_;  // the job's cell time: the stations' clock, re-based when the plan did not step
  JobJournal journal_;  // the record, the log and the events, in that order
  std::shared_ptr<bool> alive_ = std::make_shared<bool>(true);  // for the record syncer's posts
  std::array<bool, sim::kAgentCount> was_operational_{};  // read OPERATIONAL since it was last SAFE
  bool stopping_ = false;

  // Metrics.
  int loop_priority_ = 0;  // SCHED_FIFO priority of the control thread, 0 when none
  CellCounters counters_;
  StepLatencies latency_;
  std::uint32_t last_read_us_ = 0;
  StepTiming last_step_{};
  std::function<void(const StepTiming&)> step_observer_;
};

/// "idle", "running", "paused" or "fault".
[[nodiscard]] const char* to_string(Cell::Mode mode) noexcept;

}  // namespace hbeam::daemon
