#include "hbeam/daemon/cell.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>

#include "hbeam/protocol/errors.hpp"
#include "hbeam/sim/environment.hpp"

namespace hbeam::daemon {

namespace p = hbeam::protocol;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

namespace {

constexpr int kLookaheadEverySteps = 50;  // 5 s of cell time
constexpr std::chrono::milliseconds kPlanningLimit{2000};  // wall time for the start prediction
constexpr std::chrono::seconds kCheckpointEvery{1};        // wall time between progress checkpoints

std::uint32_t micros_since(Clock::time_point t0) {
  const auto us = std::chrono::duration_cast<std::chrono::microseconds>(Clock::now() - t0).count();
  return static_cast<std::uint32_t>(std::clamp<std::int64_t>(us, 0, 0xFFFFFFFF));
}

std::array<std::string, sim::kAgentCount> station_names(const DaemonConfig& config) {
  std::array<std::string, sim::kAgentCount> names;
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) names[i] = config.stations[i].name;
  return names;
}

}  // namespace

const char* to_string(Cell::Mode mode) noexcept {
  switch (mode) {
    case Cell::Mode::kIdle: return "idle";
    case Cell::Mode::kRunning: return "running";
    case Cell::Mode::kPaused: return "paused";
    case Cell::Mode::kFault: return "fault";
  }
  return "?";
}

Cell::Cell(boost::asio::io_context& io, const DaemonConfig& config,
           const std::array<boost::asio::ip::tcp::endpoint, sim::kAgentCount>& endpoints, ProductionRecord& record)
    : io_(io),
      config_(config),
      record_(record),
      bank_(io.get_executor(), config, endpoints, histograms_),
      guard_(config.cell, station_names(config)),
      controllers_(io.get_executor(), config, [this](const LookaheadResult& r) { on_lookahead(r); }),
      timer_(io),
      phase_(config.step_period()),
      clock_(config.cell.dt),
      journal_(record, station_names(config), config.cell.dt) {
  bank_.set_handlers([this](std::size_t i, const p::StateReply& st, bool restarted) { on_link_up(i, st, restarted); },
                     [this](std::size_t i, std::error_code ec) { on_link_down(i, ec); },
                     [this] { on_reads_done(); });
  record_.set_cell_clock(config.cell.dt, config.time_scale);
  // The record's syncer (its own thread) says what is on the disk; the events waiting for it go out here.
  record_.set_on_durable([this, alive = alive_, ex = io.get_executor()](std::uint64_t, std::error_code ec) {
    boost::asio::post(ex, [this, alive, ec] {
      if (!*alive) return;
      if (ec && mode_ != Mode::kFault) latch_fault("record", "the record cannot reach its disk: " + ec.message());
      journal_.on_durable(record_.durable_seq());
    });
  });
}

Cell::~Cell() {
  record_.set_on_durable(nullptr);
  *alive_ = false;
  timer_.cancel();
  controllers_.stop();  // joins the lookahead worker first
  bank_.stop();
}

std::string Cell::controller_name() const { return controllers_.name(); }

void Cell::start() {
  bank_.start();
  if (auto row = record_.unfinished_job()) {
    std::vector<int> lost_plates;
    ActiveJob j = ActiveJob::resumed(*row, lost_plates);
    j.generation = ++job_generation_;
    // A plate in progress lost its programs with the restart: it is pending again, never done twice.
    for (int plate : lost_plates) (void)record_.revert_plate(j.id, plate);
    // A restart never moves a robot by itself: the job waits, paused, for an operator's resume.
    journal_.job_restarted(j);
    job_ = std::move(j);
    mode_ = Mode::kPaused;
  }
  // A stop survives the restart: the cell comes up in it and needs reset (and resume for a job).
  if (auto stop = record_.latched_stop()) {
    mode_before_fault_ = mode_;
    mode_ = Mode::kFault;
    fault_ = stop->to_json();
    spdlog::warn("FAULT {} (latched before the restart): {}: reset, then job.resume", stop->code, stop->message);
  }
  next_tick_ = Clock::now();
  schedule_tick();
}

void Cell::schedule_tick() {
  if (stopping_) return;
  const auto period = config_.step_period();
  next_tick_ += period;
  const auto now = Clock::now();
  if (next_tick_ < now) {
    // Late: run at once, do not try to catch up, but count the whole periods lost, so that a step
    // count read as a clock can be corrected for them.
    counters_.late_periods += static_cast<std::uint64_t>((now - next_tick_) / period);
    next_tick_ = now;
  }
  // While no plan step hangs on this tick's timing (no job stepping), a read is sent where it
  // teaches most about the stations' step instants; then every tick keeps just after them.
  const bool plan_stepping = mode_ == Mode::kRunning && job_ && job_->cycle;
  const auto probe = plan_stepping ? std::nullopt : phase_.probe(now);
  next_tick_ = probe ? *probe : phase_.align(next_tick_, now);
  timer_.expires_at(next_tick_);
  timer_.async_wait([this](const boost::system::error_code& ec) {
    if (ec || stopping_) return;
    tick();
    schedule_tick();
  });
}

void Cell::tick() {
  if (bank_.read_all() == StationBank::ReadStart::kInFlight) ++counters_.overruns;
}

sim::CellState Cell::start_state() const {
  // A job's plan starts from where the robots are: home with G gripping (sim's initial state), or,
  // when a robot is elsewhere, G first going home.
  const sim::CellParams& params = config_.cell;
  sim::CellState s = sim::initial_state(params, job_->job);
  s.plates = job_->start.plates;
  s.plates_done = job_->start.plates_done;
  bool at_home = true;
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
    s.y[i] = bank_.live()[i].base_y;
    at_home = at_home && std::abs(s.y[i] - sim::home_position(params, i)) <= sim::kTolerance;
  }
  if (!at_home || bank_.live()[sim::kGripper].program != p::ProgramKind::kNone)
    s.gripper_phase = sim::GripperPhase::kReturning;
  return s;
}

void Cell::on_reads_done() {
  if (stopping_) return;
  ++counters_.loop_steps;
  const std::uint32_t read_us = micros_since(bank_.read_started());
  last_read_us_ = read_us;
  histograms_.read_five.observe(static_cast<double>(read_us) * 1e-6);
  latency_.read_five.add(read_us);
  const auto dt_us = std::max<std::uint64_t>(1, static_cast<std::uint64_t>(std::llround(config_.cell.dt * 1e6)));
  for (std::size_t i = 0; i < sim::kAgentCount; ++i)
    if (bank_.read_ok()[i])
      phase_.observe(i, bank_.read_started(), bank_.read_answered(i), bank_.live()[i].station_time_us / dt_us);

  // Safety first: a station fault or a measured separation under d_safe stops everything.
  if (mode_ != Mode::kFault) {
    if (auto v = guard_.check_reads(bank_.live(), bank_.read_ok())) latch_fault(v->code, v->message);
  }
  if (!bank_.all_read()) return;  // a link is down: no decision (a job latched link_lost)
  if (mode_ == Mode::kIdle || mode_ == Mode::kRunning) {
    bool all_operational = true;
    for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
      const p::StationState state = bank_.live()[i].state;
      if (state == p::StationState::kSafe) {
        all_operational = false;
        // SAFE after it ran OPERATIONAL, and not sent there by the cell: its watchdog tripped, the
        // outputs were held; ask again. The job asked for this motion and the plan re-bases on where
        // the station stopped; said aloud. SAFE as it came up (a job started right after) is no trip.
        // Until the enable is sent (one may be in flight), the trip is still to be reported.
        if (bank_.enable(i)) {
          if (mode_ == Mode::kRunning && was_operational_[i]) {
            ++counters_.watchdog_recoveries;
            spdlog::warn("{}: found SAFE during the job (its watchdog tripped: the master was late); enabled again",
                         bank_.name(i));
            journal_.emit({{"event", "station.watchdog"}, {"station", bank_.name(i)}, {"job", job_ ? job_->id : 0}});
          }
          was_operational_[i] = false;
        }
      } else if (state != p::StationState::kOperational) {
        all_operational = false;
        was_operational_[i] = false;
      } else {
        was_operational_[i] = true;
      }
    }
    if (mode_ == Mode::kRunning && all_operational && job_) {
      advance_job();
      return;
    }
    // A station held in SAFE (its watchdog) stopped while the others went on: the plan is re-based
    // on all of them once they run again.
    if (mode_ == Mode::kRunning && job_ && job_->cycle) {
      job_->resync = true;
      // Cell time runs on through a tick the plan does not step: the stations' clock counts it from
      // the base, or a stall would vanish from the record's makespan (a job recorded under its LB).
      // Not across a stop: that is downtime, counted apart.
      if (auto now = clock_.job_step_now(station_times())) job_->step = std::max(job_->step, *now);
    }
  }
  clock_.interrupt();
}

StationTimes Cell::station_times() const {
  StationTimes t{};
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) t[i] = bank_.live()[i].station_time_us;
  return t;
}

void Cell::record_step_timing(Clock::time_point decide_start) {
  const std::uint32_t decide_us = micros_since(decide_start);
  const std::uint32_t step_us = micros_since(bank_.read_started());
  latency_.decide.add(decide_us);
  latency_.step.add(step_us);
  histograms_.decide.observe(static_cast<double>(decide_us) * 1e-6);
  histograms_.step.observe(static_cast<double>(step_us) * 1e-6);
  last_step_ = {last_read_us_, decide_us, step_us};
  if (step_observer_) step_observer_(last_step_);
}

void Cell::advance_job() {
  ActiveJob& j = *job_;
  const sim::CellParams& params = config_.cell;
  if (!j.cycle) {
    clock_.interrupt();
    if (!config_.lookahead) {
      begin_plan(Prediction{});  // configured without predictions: the plan starts at once
      return;
    }
    // Waiting for the start prediction; a worker that does not answer in time does not hold the job.
    if (Clock::now() - j.planning_since > kPlanningLimit) {
      spdlog::warn("job {}: no start prediction within {} ms; starting without one", j.id, kPlanningLimit.count());
      begin_plan(Prediction{});
    }
    return;
  }
  const auto decide_start = Clock::now();
  const auto views = bank_.views();
  sim::Controller& controller = controllers_.active();
  if (j.resync) {
    j.cycle->resync(views);
    // Not a reset: a planner whose plan still holds keeps it, so a re-base costs no search on this
    // thread (a search that outlasted the stations' watchdogs would stop them again, and again).
    controller.resync(params, j.job, j.cycle->state());
    j.resync = false;
    clock_.interrupt();
  }
  const int clock = clock_.step_tick(station_times(), j.step, j.cycle->plan_step());
  // The plan step for the commands of the stations' next step.
  const int elapsed = clock_.base_plan_step() + clock + 1 - j.cycle->plan_step();
  const CycleStep r = j.cycle->step(views, controller, elapsed);
  counters_.catch_up_steps += static_cast<std::uint64_t>(r.caught_up);
  if (r.collision) {
    latch_fault("plan_collision", "the controller's step would bring a track under d_safe; nothing moved");
    return;
  }
  for (std::size_t e = 0; e < r.event_count && job_ && mode_ == Mode::kRunning; ++e) on_event(r.events[e]);
  // A fault latched above (the record refusing a write) or the job's end stops the step here.
  if (!job_ || mode_ != Mode::kRunning) return;
  if (r.held) ++counters_.held_steps;
  if (!r.advanced) ++counters_.plan_waits;
  supervise(r);
  if (!job_ || mode_ != Mode::kRunning) return;
  dispatch(r.intents);
  record_step_timing(decide_start);

  // Cell time: the station steps that passed.
  const int before = j.step;
  j.step = std::max(j.step, clock_.base_job_step() + clock + 1);
  if (Clock::now() - j.checkpointed_at >= kCheckpointEvery) {
    j.checkpointed_at = Clock::now();
    journal_.checkpoint(j, false);
  }
  if (j.lookahead_due || j.step / kLookaheadEverySteps != before / kLookaheadEverySteps) {
    j.lookahead_due = false;
    request_lookahead(false);
  }
  if (j.step >= params.max_steps) {
    spdlog::error("job {}: not done in {} steps", j.id, params.max_steps);
    finish_job(false);
  }
}

void Cell::on_event(const CycleEvent& event) {
  ActiveJob& j = *job_;
  if (event.kind != CycleEvent::Kind::kJobDone) {
    j.progress.on_plate_event(j.step, controllers_.last_tag());
    j.lookahead_due = true;
  }
  switch (event.kind) {
    case CycleEvent::Kind::kPlateStart:
      if (auto ec = journal_.record_plate_start(j, event.plate, event.welder)) {
        latch_fault("record", "cannot record the start of plate " + std::to_string(event.plate) + ": " +
                                  ec.message());
        return;
      }
      j.in_progress_plate = event.plate;
      j.plates[static_cast<std::size_t>(event.plate)] = sim::PlateStatus::kInProgress;
      journal_.announce_plate_start(j, event.plate, event.welder);
      break;
    case CycleEvent::Kind::kPlateDone:
      // Committed before it is reported anywhere.
      if (auto ec = journal_.record_plate_done(j, event.plate, event.welder)) {
        latch_fault("record", "cannot record plate " + std::to_string(event.plate) + " done: " + ec.message());
        return;
      }
      ++j.plates_done;
      ++counters_.plates_completed;
      j.in_progress_plate = -1;
      j.plates[static_cast<std::size_t>(event.plate)] = sim::PlateStatus::kDone;
      journal_.announce_plate_done(j, event.plate, event.welder);
      break;
    case CycleEvent::Kind::kJobDone:
      finish_job(true);
      break;
  }
}

void Cell::supervise(const CycleStep& r) {
  ActiveJob& j = *job_;
  const Supervision v = j.progress.observe(j.step, r, j.cycle->plan_step(), j.cycle->resync_travel_steps());
  using Verdict = Supervision::Verdict;
  if (v.verdict == Verdict::kOnPace) return;
  const sim::CellState& s = j.cycle->state();
  if (v.verdict == Verdict::kStalled) {
    const std::string why = v.stall_reason();
    // What the plan did meanwhile, for whoever reads the log: held for a trailing station, or waiting.
    spdlog::warn("job {}: stalled at plan step {} (gripper {}, coop plate {}, welder {}): {} held and {} waiting "
                 "steps since the last plate event",
                 j.id, s.step, to_string(s.gripper_phase), s.coop_plate, s.coop_welder, v.held, v.waiting);
    if (controllers_.can_fall_back()) {
      fall_back(why);
      j.progress.restart_count(j.step);
      request_lookahead(false);
      return;
    }
    latch_fault("stall", why + " with the " + controllers_.name());
    return;
  }
  // A station that follows none of the plan's recent states: its command was lost or refused, or it
  // cannot move as planned. The plan waits for it a while, then the cell stops, naming it.
  clock_.interrupt();  // the plan waits: the stations' clock is counted afresh after
  const auto a = static_cast<std::size_t>(r.lost_agent);
  const auto expected = ProductionCycle::expected_program(config_.cell, s, a);
  const auto& live = bank_.live();
  auto describe = [&] {
    return config_.stations[a].name + ": planned y " + std::to_string(s.y[a]) + " " +
           std::string(p::to_string(expected.first)) + " step " + std::to_string(expected.second) + ", read y " +
           std::to_string(live[a].base_y) + " target " + std::to_string(live[a].target_y) + " " +
           std::string(p::to_string(live[a].program)) + " step " + std::to_string(live[a].program_step);
  };
  switch (v.verdict) {
    case Verdict::kWaitBegins:
      spdlog::info("job {}: the plan waits at plan step {} for {}", j.id, s.step, describe());
      break;
    case Verdict::kResync:  // twice in a row: re-base the plan on what the stations do
      j.resync = true;
      ++counters_.resyncs;
      break;
    case Verdict::kNotFollowing:
      latch_fault("not_following", "the plan waited " + std::to_string(v.lost_steps) + " steps for " + describe());
      break;
    default:
      break;
  }
}

void Cell::fall_back(const std::string& reason) {
  const std::string from = controllers_.fall_back(reason);
  if (job_ && job_->cycle) controllers_.active().reset(config_.cell, job_->job, job_->cycle->state());
  journal_.fallback(job_ ? job_->id : 0, job_ ? job_->step : 0, from, controllers_.name(), reason);
}

void Cell::dispatch(const std::array<StationIntent, sim::kAgentCount>& intents) {
  if (mode_ != Mode::kRunning) return;  // never a move while faulted or paused
  MoveTargets targets{};
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) targets[i] = intents[i].move_to;
  const TransitCheck transit = guard_.hold_in_transit(bank_.live(), targets);
  counters_.transit_holds += static_cast<std::uint64_t>(transit.holds);
  for (std::size_t w = 0; w < sim::kAgentCount; ++w)
    if (transit.stop[w]) bank_.link(w).call(p::StopRequest{}, [](std::error_code, p::Ack) {});
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
    if (targets[i]) {
      const double speed = i == sim::kGripper ? config_.cell.gripper_speed : config_.cell.welder_speed;
      ++counters_.moves_sent;
      bank_.link(i).call(p::MoveBaseRequest{*targets[i], speed}, [this, i](std::error_code ec, p::MoveBaseReply) {
        if (ec && !is_link_failure(ec) && ec != std::errc::operation_canceled) {
          ++counters_.refused_commands;
          spdlog::debug("{}: move refused: {}", config_.stations[i].name, ec.message());
        }
      });
    }
    if (intents[i].program) start_program(i, *intents[i].program, intents[i].plate_id);
  }
}

void Cell::start_program(std::size_t agent, p::ProgramKind kind, std::uint32_t plate_id) {
  const std::uint64_t gen = job_ ? job_->generation : 0;
  bank_.link(agent).call(p::RunProgramRequest{kind, plate_id},
                      [this, agent, kind, plate_id, gen](std::error_code ec, p::RunProgramReply) {
    if (!ec) return;
    if (ec != std::errc::operation_canceled && !is_link_failure(ec)) ++counters_.refused_commands;
    // Not started: sent again at the next step (SAFE for a moment, a lost link). Busy: the station
    // was still finishing something; sent again only while it shows no program early in the phase,
    // so a program is never run twice. A station that never starts it is named by supervise().
    if (job_ && job_->generation == gen && job_->cycle) {
      if (ec == p::ExceptionCode::kBusy) {
        job_->cycle->retry_when_idle(agent);
        return;
      }
      job_->cycle->forget_sent(agent);
    }
    spdlog::warn("{}: {} for plate {} refused: {}", config_.stations[agent].name, p::to_string(kind), plate_id,
                 ec.message());
  });
}

void Cell::finish_job(bool success) {
  last_job_ = journal_.record_job_end(*job_, success, controllers_.name());
  if (success) ++counters_.jobs_completed;
  job_.reset();
  mode_ = Mode::kIdle;
  if (!success) bank_.stop_all(false);
  controllers_.restore_primary();  // the next job starts with the configured scheduler again
  journal_.announce_job_end(last_job_);
}

void Cell::request_lookahead(bool at_start) {
  if (!job_ || !config_.lookahead) return;
  (void)controllers_.submit_lookahead(job_->job, at_start || !job_->cycle ? job_->start : job_->cycle->state(),
                                      at_start);
}

void Cell::on_lookahead(const LookaheadResult& r) {
  if (!job_ || stopping_ || !controllers_.take(r.tag)) return;  // the job or its controller is gone, or a newer one was taken
  if (!job_->cycle) {
    if (!r.first.success && controllers_.can_fall_back())
      fall_back(r.first.collision ? "lookahead predicts a collision" : "lookahead predicts a timeout");
    begin_plan(r.planner && !r.first.success ? *r.planner : r.first);
    return;
  }
  ActiveJob& j = *job_;
  j.eta_makespan_steps = r.first.makespan_steps;
  // Its verdict holds even when asked before the last plate event; its next event then does not.
  j.progress.on_prediction(r.tag, r.first.next_event_step);
  if (!r.first.success && controllers_.can_fall_back()) {
    fall_back(std::string(r.first.collision ? "lookahead predicts a collision" : "lookahead predicts a timeout") +
              " at plan step " + std::to_string(j.cycle->plan_step()));
    request_lookahead(false);
  }
}

void Cell::begin_plan(const Prediction& prediction) {
  ActiveJob& j = *job_;
  j.predicted_steps = prediction.makespan_steps;
  j.eta_makespan_steps = prediction.makespan_steps;
  j.progress.begin(j.step, prediction.next_event_step);
  try {
    j.cycle.emplace(config_.cell, j.job, j.start);
  } catch (const std::exception& e) {
    latch_fault("plan", std::string("cannot plan the job: ") + e.what());
    return;
  }
  controllers_.active().reset(config_.cell, j.job, j.start);
  // The job's steps are the stations' from the plan's first step: the clock's base is taken then
  // (a job started the moment the last ended would otherwise count from that job's base).
  clock_.restart();
  journal_.plan_begun(j, controllers_.name());
}

CommandReply Cell::start_job(const sim::Job& job, std::optional<std::uint64_t> seed) {
  if (job_) return CommandReply::failure("a job is active (job " + std::to_string(job_->id) + ")");
  if (mode_ == Mode::kFault) return CommandReply::failure("a fault is latched: reset first");
  if (auto err = sim::check_job(job, config_.cell)) return CommandReply::failure("bad job: " + *err);
  if (auto why = bank_.not_ready_reason()) return CommandReply::failure("cannot start: " + *why);
  job_ = ActiveJob::fresh(job, seed, config_.cell);
  job_->generation = ++job_generation_;
  job_->start = start_state();
  if (auto ec = journal_.create_job(*job_, controllers_.name())) {
    job_.reset();
    return CommandReply::failure("cannot record the job: " + ec.message());
  }
  // The plan starts when the start prediction is in (off this thread); its steps are the job's.
  job_->planning_since = Clock::now();
  request_lookahead(true);
  mode_ = Mode::kRunning;
  journal_.job_started(*job_, controllers_.name());
  return CommandReply::success({{"job", job_->id},
                                {"plates", job.size()},
                                {"lb_steps", job_->lb_steps},
                                {"controller", controllers_.name()}});
}

CommandReply Cell::pause() {
  if (mode_ != Mode::kRunning || !job_) return CommandReply::failure("no running job");
  mode_ = Mode::kPaused;
  bank_.stop_all(true);
  was_operational_.fill(false);  // sent to SAFE by the cell, not by a watchdog
  journal_.paused(*job_, "pause");
  return CommandReply::success();
}

CommandReply Cell::resume() {
  if (mode_ == Mode::kFault) return CommandReply::failure("a fault is latched: reset first");
  if (mode_ == Mode::kRunning) return CommandReply::failure("already running");
  if (mode_ == Mode::kIdle) return CommandReply::failure("no paused job");
  if (auto why = bank_.not_ready_reason()) return CommandReply::failure("cannot resume: " + *why);
  if (job_) {
    if (auto ec = journal_.record_resume(*job_))
      return CommandReply::failure("cannot record the resume: " + ec.message());
  }
  mode_ = Mode::kRunning;
  bank_.enable_all();
  if (job_) {
    // The stations stopped where they were: the plan is re-based on them at the next step. A job
    // found in the record after a restart starts its plan from where the robots are.
    if (job_->cycle) {
      job_->resync = true;
      clock_.restart();  // the stop's time is downtime: counted afresh from the next step
    } else {
      job_->start = start_state();
      job_->planning_since = Clock::now();
      request_lookahead(true);
    }
    // The pause is not a stall: counted afresh, the plan (which stood still) expecting what it did.
    job_->progress.begin(job_->step, job_->progress.next_event_expected());
    journal_.resumed(*job_);
  }
  return CommandReply::success();
}

CommandReply Cell::estop(const std::string& reason) {
  latch_fault("estop", reason);
  return CommandReply::success();
}

CommandReply Cell::reset() {
  if (mode_ != Mode::kFault) return CommandReply::failure("no fault latched");
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
    if (!bank_.up(i)) return CommandReply::failure("cannot reset: the link to " + bank_.name(i) + " is down");
  }
  bank_.reset_faults();
  const json cleared = std::exchange(fault_, nullptr);
  // A job stays paused until resume; an idle cell is enabled again at once (it has nothing to move).
  mode_ = job_ ? Mode::kPaused : Mode::kIdle;
  if (mode_ == Mode::kIdle) bank_.enable_all();
  journal_.fault_reset(job_ ? job_->id : 0, cleared);
  return CommandReply::success({{"state", to_string(mode_)}});
}

void Cell::external_alert(const std::string& source, const std::string& message) {
  latch_fault("alert", source + ": " + message);
}

void Cell::latch_fault(const std::string& code, const std::string& message) {
  bank_.stop_all(true);
  was_operational_.fill(false);  // sent to SAFE by the cell, not by a watchdog
  if (mode_ == Mode::kFault) {
    spdlog::warn("fault (already latched): {}: {}", code, message);
    return;
  }
  mode_before_fault_ = mode_;
  mode_ = Mode::kFault;
  ++counters_.faults_latched;
  ++counters_.faults_by_kind[code];
  const std::int64_t job = job_ ? job_->id : 0;
  if (job_) journal_.checkpoint(*job_, true);
  fault_ = journal_.record_fault(job, code, message);
  journal_.announce_fault(job, code, message);
}

void Cell::on_link_up(std::size_t i, const p::StateReply& st, bool restarted) {
  // A station whose clock went back was restarted: a program it was running is lost, not done.
  if (restarted && job_ && job_->cycle) {
    job_->resync = true;
    spdlog::warn("job {}: station {} restarted; its program is run again on resume", job_->id, bank_.name(i));
  }
  if (st.state == p::StationState::kFault && mode_ != Mode::kFault)
    latch_fault("station_fault", bank_.name(i) + ": " + std::string(p::to_string(st.fault)));
  // Only an idle cell enables a station that comes back: a job never restarts by itself.
  if (mode_ == Mode::kIdle && st.state == p::StationState::kSafe) (void)bank_.enable(i);
  journal_.emit({{"event", "link.up"}, {"station", bank_.name(i)}});
}

void Cell::on_link_down(std::size_t i, std::error_code ec) {
  const std::string& name = config_.stations[i].name;
  was_operational_[i] = false;
  phase_.forget(i);
  journal_.emit({{"event", "link.down"}, {"station", name}, {"error", ec.message()}});
  if (stopping_) return;
  // A lost link during a job may leave a robot moving: the whole cell stops.
  if (job_ && mode_ != Mode::kIdle) latch_fault("link_lost", name + ": " + ec.message());
}

void Cell::shutdown(std::function<void()> done) {
  // A job stopped by the shutdown waits for a resume after the restart (the record pauses it).
  if (job_ && mode_ == Mode::kRunning) {
    journal_.paused(*job_, "shutdown");
  }
  stopping_ = true;
  timer_.cancel();
  was_operational_.fill(false);
  bank_.stop_and_safe_all(std::move(done));
}

std::array<Cell::RobotView, sim::kAgentCount> Cell::robots() const {
  std::array<RobotView, sim::kAgentCount> r{};
  for (std::size_t i = 0; i < sim::kAgentCount; ++i)
    r[i] = {bank_.live()[i].base_y, bank_.live()[i].joints, bank_.live()[i].state, bank_.up(i),
            bank_.live()[i].target_y, bank_.live()[i].program};
  return r;
}

Cell::JobProgress Cell::job_progress() const noexcept {
  return job_ ? job_->progress_figures(config_.cell.dt, config_.time_scale) : JobProgress{};
}

json Cell::status() const {
  json robots = json::array();
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
    const auto& st = bank_.live()[i];
    if (!bank_.up(i)) {
      // No stale position: what is not read is not known.
      robots.push_back({{"name", config_.stations[i].name}, {"link", "down"}, {"state", "unknown"}, {"y", nullptr},
                        {"target_y", nullptr}, {"program", nullptr}, {"joints", nullptr}});
      continue;
    }
    robots.push_back({{"name", config_.stations[i].name},
                      {"link", "up"},
                      {"state", bank_.seen(i) ? std::string(p::to_string(st.state)) : "unknown"},
                      {"y", st.base_y},
                      {"target_y", st.target_y},
                      {"program", std::string(p::to_string(st.program))},
                      {"joints", st.joints}});
  }
  json j = {{"state", to_string(mode_)},
            {"fault", fault_},
            {"controller", controllers_.name()},
            {"time_scale", config_.time_scale},
            {"beam_length", config_.cell.beam_length},
            {"dt", config_.cell.dt},
            {"robots", robots},
            {"last_job", last_job_},
            {"latency", latency_.to_json()}};
  j["job"] = job_ ? job_->status_json(config_.cell.dt, config_.time_scale) : json(nullptr);
  if (!controllers_.fallback_reason().empty()) j["controller_fallback"] = controllers_.fallback_reason();
  return j;
}

json Cell::metrics() const {
  json m = counters_.to_json();
  m["loop_realtime_priority"] = loop_priority_;
  m["lookaheads"] = controllers_.lookaheads();
  m["fallbacks"] = controllers_.fallbacks();
  m["step_phase"] = {{"known", phase_.known()},
                     {"read_after_step_us", phase_.read_after_step_us()},
                     {"spread_us", phase_.spread_us()}};
  m["links"] = bank_.links_json();
  m["latency"] = latency_.to_json();
  return m;
}

json Cell::history(int limit) {
  json out = json::array();
  for (const auto& row : record_.history(limit)) out.push_back(row.to_json());
  return out;
}

}  // namespace hbeam::daemon
