#pragma once
/// @file The cell: the five station links, the control loop, the safety checks, the job's production
/// cycle and its record. Everything runs on one io_context thread, which owns all of this state.

#include "hbeam/daemon/station_link.hpp"  // first: Asio headers

#include <array>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "hbeam/daemon/daemon_config.hpp"
#include "hbeam/daemon/production_record.hpp"
#include "hbeam/daemon/prometheus.hpp"
#include "hbeam/policy/model_file.hpp"
#include "hbeam/sim/cell_rules.hpp"
#include "hbeam/sim/controller.hpp"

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

/// A prediction of the rest of a job from a state, made in the embedded environment.
struct Prediction {
  bool success = false;    ///< the job finishes without collision or timeout
  bool collision = false;  ///< a collision was predicted
  bool timeout = false;    ///< the step limit was predicted to pass
  int makespan_steps = 0;  ///< predicted makespan (absolute job steps)
};

/// The cell. Use it only from its io_context's thread.
class Cell {
 public:
  /// Cell mode as status reports it.
  enum class Mode { kIdle, kRunning, kPaused, kFault };
  /// Receives events (plate done, fault, job done...) as JSON objects.
  using EventSink = std::function<void(const nlohmann::json&)>;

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
  void set_event_sink(EventSink sink) { events_ = std::move(sink); }

  /// Starts a job (checked against the cell's rules); refused while one is active.
  [[nodiscard]] CommandReply start_job(const sim::Job& job, std::optional<std::uint64_t> seed);
  /// Pauses a running job: motion stops, stations SAFE.
  [[nodiscard]] CommandReply pause();
  /// Resumes a paused job (also after reset), or re-enables an idle cell after reset.
  [[nodiscard]] CommandReply resume();
  /// Emergency stop: stop to every station and a latched fault.
  [[nodiscard]] CommandReply estop(const std::string& reason);
  /// Clears a latched fault (stations' faults too); the job stays paused until resume.
  [[nodiscard]] CommandReply reset();

  /// The status object: mode, fault, job progress and ETA (with each plate's y, side and status), robots,
  /// latency, and the cell's beam_length (m) and dt (s) for drawing.
  [[nodiscard]] nlohmann::json status() const;
  /// Counters of the loop and the links (with frames sent, received and rejected by reason), faults by kind.
  [[nodiscard]] nlohmann::json metrics() const;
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
  };
  /// The robots as last read.
  [[nodiscard]] std::array<RobotView, sim::kAgentCount> robots() const;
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
  [[nodiscard]] std::uint64_t loop_steps() const noexcept { return loop_steps_; }

 private:
  enum class GPhase { kGripping, kCarrying, kSnapping, kCooperating, kReturning, kFinalReturn, kDone };
  enum class Slot { kIdle, kSent, kRunning, kDone };
  struct ActiveJob {
    std::int64_t id = 0;
    sim::Job job;
    std::optional<std::uint64_t> seed;
    std::array<sim::PlateStatus, sim::kMaxPlates> plates{};
    int plates_done = 0;
    int step = 0;
    GPhase g = GPhase::kReturning;
    Slot g_slot = Slot::kIdle;
    Slot w_slot = Slot::kIdle;
    int coop_plate = -1;
    int coop_welder = -1;
    std::uint32_t grips = 0;
    int lb_steps = 0;
    int predicted_steps = 0;     // at start
    int eta_makespan_steps = 0;  // latest lookahead
    std::uint64_t generation = 0;
  };

  void tick();
  void schedule_tick();
  void on_reads_done();
  void advance_job();
  void complete_plate();
  void finish_job(bool success);
  void dispatch(const std::array<std::optional<double>, sim::kAgentCount>& targets,
                const std::array<bool, sim::kAgentCount>& decided);
  void start_program(std::size_t agent, protocol::ProgramKind kind, std::uint32_t plate_id, bool gripper_slot);
  void latch_fault(const std::string& code, const std::string& message);
  void stop_all(bool to_safe);
  void set_operational_all();
  void on_link_up(std::size_t i, const protocol::StateReply& st);
  void on_link_down(std::size_t i, std::error_code ec);
  void forget_lost_programs(std::size_t i);
  void emit(nlohmann::json event);
  void choose_controller_for_job();
  void run_lookahead(bool at_start);
  [[nodiscard]] Prediction predict(sim::Controller& controller, const sim::CellState& state) const;
  [[nodiscard]] sim::CellState live_state() const;
  [[nodiscard]] bool at_rest(std::size_t agent, double y) const noexcept;
  [[nodiscard]] std::unique_ptr<sim::Controller> make_controller(bool learned) const;

  boost::asio::io_context& io_;
  DaemonConfig config_;
  ProductionRecord& record_;
  std::array<std::unique_ptr<StationLink>, sim::kAgentCount> links_;
  boost::asio::steady_timer timer_;
  std::chrono::steady_clock::time_point next_tick_{};
  std::optional<policy::Model> model_;  // the learned model, when loadable
  std::unique_ptr<sim::Controller> controller_;
  bool use_learned_ = false;
  std::string fallback_reason_;

  Mode mode_ = Mode::kIdle;
  Mode mode_before_fault_ = Mode::kIdle;
  nlohmann::json fault_ = nullptr;
  std::optional<ActiveJob> job_;
  std::uint64_t job_generation_ = 0;
  nlohmann::json last_job_ = nullptr;

  std::array<protocol::StateReply, sim::kAgentCount> live_{};
  std::array<bool, sim::kAgentCount> read_ok_{};
  std::array<bool, sim::kAgentCount> seen_{};
  std::array<bool, sim::kAgentCount> op_requested_{};
  bool step_in_flight_ = false;
  int pending_reads_ = 0;
  std::chrono::steady_clock::time_point read_started_{};
  bool stopping_ = false;
  EventSink events_;

  // Metrics.
  std::uint64_t loop_steps_ = 0;
  std::uint64_t overruns_ = 0;
  std::uint64_t late_periods_ = 0;  // whole step periods lost because a tick started late
  std::uint64_t transit_holds_ = 0;
  std::uint64_t shield_adjustments_ = 0;
  std::uint64_t watchdog_recoveries_ = 0;
  std::uint64_t refused_commands_ = 0;
  std::uint64_t moves_sent_ = 0;
  std::uint64_t plates_completed_ = 0;
  std::uint64_t jobs_completed_ = 0;
  std::uint64_t faults_latched_ = 0;
  std::uint64_t lookaheads_ = 0;
  std::vector<std::uint32_t> read_latency_us_;    // ring
  std::vector<std::uint32_t> decide_latency_us_;  // ring
  std::size_t read_latency_next_ = 0;
  std::size_t decide_latency_next_ = 0;
  std::vector<std::uint32_t> step_latency_us_;  // ring
  std::size_t step_latency_next_ = 0;
  std::uint32_t last_read_us_ = 0;
  StepTiming last_step_{};
  prometheus::CellHistograms histograms_;
  std::map<std::string, std::uint64_t, std::less<>> faults_by_kind_;
  std::function<void(const StepTiming&)> step_observer_;
};

/// "idle", "running", "paused" or "fault".
[[nodiscard]] const char* to_string(Cell::Mode mode) noexcept;

}  // namespace hbeam::daemon
