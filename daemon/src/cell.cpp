#include "hbeam/daemon/cell.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>

#include "hbeam/policy/learned_controller.hpp"
#include "hbeam/protocol/errors.hpp"
#include "hbeam/sim/environment.hpp"
#include "hbeam/sim/planner.hpp"

namespace hbeam::daemon {

namespace p = hbeam::protocol;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

namespace {

constexpr std::size_t kLatencyRing = 2048;
constexpr int kLookaheadEverySteps = 50;  // 5 s of cell time

std::uint32_t micros_since(Clock::time_point t0) {
  const auto us = std::chrono::duration_cast<std::chrono::microseconds>(Clock::now() - t0).count();
  return static_cast<std::uint32_t>(std::clamp<std::int64_t>(us, 0, 0xFFFFFFFF));
}

json percentiles(std::vector<std::uint32_t> v) {
  if (v.empty()) return {{"count", 0}};
  std::sort(v.begin(), v.end());
  auto at = [&](double q) { return v[static_cast<std::size_t>(q * static_cast<double>(v.size() - 1))]; };
  return {{"count", v.size()}, {"p50_us", at(0.5)}, {"p99_us", at(0.99)}, {"max_us", v.back()}};
}

const char* to_string_phase(sim::GripperPhase ph) {
  switch (ph) {
    case sim::GripperPhase::kGripping: return "gripping";
    case sim::GripperPhase::kCarrying: return "carrying";
    case sim::GripperPhase::kCooperating: return "cooperating";
    case sim::GripperPhase::kReturning: return "returning";
    case sim::GripperPhase::kFinalReturn: return "final_return";
    case sim::GripperPhase::kDone: return "done";
  }
  return "?";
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
    : io_(io), config_(config), record_(record), timer_(io) {
  const LinkTiming timing{config.connect_timeout, config.request_timeout, config.backoff_min, config.backoff_max};
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
    const auto& s = config.stations[i];
    links_[i] = std::make_unique<StationLink>(io.get_executor(), s.name, s.role, s.id, endpoints[i], timing);
    links_[i]->set_handlers([this, i](const p::StateReply& st) { on_link_up(i, st); },
                            [this, i](std::error_code ec) { on_link_down(i, ec); });
    links_[i]->set_round_trip_observer([this, i](Clock::duration d) {
      histograms_.round_trip[i].observe(std::chrono::duration_cast<std::chrono::nanoseconds>(d));
    });
  }
  if (!config.model.empty()) {
    try {
      model_ = policy::load_model(config.model, static_cast<std::uint32_t>(sim::kObservationLayoutVersion));
      auto probe = std::make_unique<policy::LearnedController>(*model_, policy::algorithm_name(*model_));
      use_learned_ = true;
      spdlog::info("controller: learned model '{}' ({})", config.model, probe->name());
    } catch (const std::exception& e) {
      model_.reset();
      fallback_reason_ = e.what();
      spdlog::warn("controller: model '{}' cannot be used ({}); the planner decides", config.model, e.what());
    }
  } else {
    spdlog::info("controller: planner (no model given)");
  }
  controller_ = make_controller(use_learned_);
  read_latency_us_.reserve(kLatencyRing);
  decide_latency_us_.reserve(kLatencyRing);
  step_latency_us_.reserve(kLatencyRing);
}

Cell::~Cell() {
  timer_.cancel();
  for (auto& l : links_) l->stop();
}

std::unique_ptr<sim::Controller> Cell::make_controller(bool learned) const {
  if (learned && model_) return std::make_unique<policy::LearnedController>(*model_, policy::algorithm_name(*model_));
  return std::make_unique<sim::Planner>();
}

std::string Cell::controller_name() const { return controller_->name(); }

void Cell::start() {
  for (auto& l : links_) l->start();
  if (auto row = record_.unfinished_job()) {
    ActiveJob j;
    j.id = row->id;
    j.job = row->job();
    j.seed = row->seed;
    j.lb_steps = row->lb_steps;
    j.predicted_steps = row->predicted_steps;
    j.generation = ++job_generation_;
    for (const auto& pr : row->plates) {
      const auto idx = static_cast<std::size_t>(pr.index);
      if (pr.status == "done") {
        j.plates[idx] = sim::PlateStatus::kDone;
        ++j.plates_done;
        j.step = std::max(j.step, pr.done_step);
      } else {
        // A plate in progress lost its programs with the restart: it is pending again, never done twice.
        if (pr.status == "in_progress") (void)record_.revert_plate(j.id, pr.index);
        j.plates[idx] = sim::PlateStatus::kPending;
      }
    }
    j.g = GPhase::kReturning;  // G goes home and grips again; Returning turns into Gripping at home
    spdlog::info("job {}: resuming from the record, {} of {} plates done", j.id, j.plates_done, j.job.size());
    (void)record_.add_event(j.id, "job.resume", -1, json{{"plates_done", j.plates_done}}.dump());
    job_ = std::move(j);
    mode_ = Mode::kRunning;
    controller_->reset(config_.cell, job_->job, live_state());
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
    late_periods_ += static_cast<std::uint64_t>((now - next_tick_) / period);
    next_tick_ = now;
  }
  timer_.expires_at(next_tick_);
  timer_.async_wait([this](const boost::system::error_code& ec) {
    if (ec || stopping_) return;
    tick();
    schedule_tick();
  });
}

void Cell::tick() {
  if (step_in_flight_) {
    ++overruns_;
    return;
  }
  for (const auto& l : links_)
    if (!l->up()) return;
  step_in_flight_ = true;
  pending_reads_ = static_cast<int>(sim::kAgentCount);
  read_started_ = Clock::now();
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
    read_ok_[i] = false;
    links_[i]->call(p::ReadStateRequest{}, [this, i](std::error_code ec, p::StateReply st) {
      if (!ec) {
        live_[i] = st;
        seen_[i] = true;
        read_ok_[i] = true;
      }
      if (--pending_reads_ == 0) on_reads_done();
    });
  }
}

sim::CellState Cell::live_state() const {
  sim::CellState s;
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) s.y[i] = live_[i].base_y;
  if (!job_) {
    s.gripper_phase = sim::GripperPhase::kDone;
    return s;
  }
  const ActiveJob& j = *job_;
  s.step = j.step;
  s.plates = j.plates;
  s.plates_done = j.plates_done;
  s.coop_plate = -1;
  s.coop_welder = -1;
  switch (j.g) {
    case GPhase::kGripping:
      s.gripper_phase = sim::GripperPhase::kGripping;
      s.phase_steps = live_[sim::kGripper].program == p::ProgramKind::kGrip ? live_[sim::kGripper].program_step : 0;
      break;
    case GPhase::kCarrying: s.gripper_phase = sim::GripperPhase::kCarrying; break;
    case GPhase::kSnapping:
    case GPhase::kCooperating:
      s.gripper_phase = sim::GripperPhase::kCooperating;
      s.phase_steps = live_[sim::kGripper].program == p::ProgramKind::kRivet ? live_[sim::kGripper].program_step : 0;
      s.coop_plate = j.coop_plate;
      s.coop_welder = j.coop_welder;
      break;
    case GPhase::kReturning: s.gripper_phase = sim::GripperPhase::kReturning; break;
    case GPhase::kFinalReturn: s.gripper_phase = sim::GripperPhase::kFinalReturn; break;
    case GPhase::kDone: s.gripper_phase = sim::GripperPhase::kDone; break;
  }
  for (std::size_t w = sim::kW1; w <= sim::kW4; ++w) {
    sim::WelderPhase ph = sim::WelderPhase::kFree;
    if (j.g == GPhase::kFinalReturn) ph = sim::WelderPhase::kFinalReturn;
    if (j.g == GPhase::kDone) ph = sim::WelderPhase::kDone;
    if (static_cast<int>(w) == j.coop_welder && j.w_slot != Slot::kDone) ph = sim::WelderPhase::kCooperating;
    s.welder_phase[w - 1] = ph;
  }
  if (j.coop_plate >= 0 && j.plates[static_cast<std::size_t>(j.coop_plate)] == sim::PlateStatus::kPending)
    s.plates[static_cast<std::size_t>(j.coop_plate)] = sim::PlateStatus::kInProgress;
  return s;
}

bool Cell::at_rest(std::size_t agent, double y) const noexcept {
  const auto& st = live_[agent];
  return st.target_y == st.base_y && std::abs(st.base_y - y) <= sim::kTolerance;
}

void Cell::on_reads_done() {
  step_in_flight_ = false;
  if (stopping_) return;
  for (bool ok : read_ok_)
    if (!ok) return;  // a link failed: on_link_down handles it
  ++loop_steps_;
  const std::uint32_t read_us = micros_since(read_started_);
  last_read_us_ = read_us;
  histograms_.read_five.observe(static_cast<double>(read_us) * 1e-6);
  if (read_latency_us_.size() < kLatencyRing)
    read_latency_us_.push_back(read_us);
  else
    read_latency_us_[read_latency_next_++ % kLatencyRing] = read_us;

  // Safety first: a station fault or a measured separation under d_safe stops everything.
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
    if (live_[i].state == p::StationState::kFault && mode_ != Mode::kFault) {
      latch_fault("station_fault", config_.stations[i].name + ": " + std::string(p::to_string(live_[i].fault)));
    }
  }
  sim::CellState measured;
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) measured.y[i] = live_[i].base_y;
  if (mode_ != Mode::kFault && sim::has_collision(config_.cell, measured)) {
    latch_fault("separation", "measured track separation under d_safe (left " +
                                  std::to_string(sim::track_separation(measured, 0)) + " m, right " +
                                  std::to_string(sim::track_separation(measured, 1)) + " m)");
  }
  if (mode_ == Mode::kIdle || mode_ == Mode::kRunning) {
    bool all_operational = true;
    for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
      if (live_[i].state == p::StationState::kSafe) {
        all_operational = false;
        if (!op_requested_[i]) {
          // Its watchdog tripped (or it was just brought up): the outputs were held, ask again.
          if (seen_[i] && mode_ == Mode::kRunning) ++watchdog_recoveries_;
          op_requested_[i] = true;
          links_[i]->call(p::SetStateRequest{p::StationState::kOperational},
                          [this, i](std::error_code, p::TransitionReply) { op_requested_[i] = false; });
        }
      } else if (live_[i].state != p::StationState::kOperational) {
        all_operational = false;
      }
    }
    if (mode_ == Mode::kRunning && all_operational && job_) advance_job();
  }
}

void Cell::advance_job() {
  ActiveJob& j = *job_;
  const sim::CellParams& params = config_.cell;
  const auto decide_start = Clock::now();
  const double g_home = sim::home_position(params, sim::kGripper);
  std::array<std::optional<double>, sim::kAgentCount> targets{};
  std::array<bool, sim::kAgentCount> decided{};
  const auto& g = live_[sim::kGripper];

  // The production cycle, driven by what the stations report.
  switch (j.g) {
    case GPhase::kGripping:
      if (j.g_slot == Slot::kIdle) {
        if (at_rest(sim::kGripper, g_home)) start_program(sim::kGripper, p::ProgramKind::kGrip, ++j.grips, true);
      } else if (j.g_slot == Slot::kRunning && g.program == p::ProgramKind::kNone) {
        j.g_slot = Slot::kIdle;
        j.g = GPhase::kCarrying;
      }
      break;
    case GPhase::kSnapping: {
      const double y = j.job[static_cast<std::size_t>(j.coop_plate)].y;
      const auto w = static_cast<std::size_t>(j.coop_welder);
      const auto plate_id = static_cast<std::uint32_t>(j.coop_plate + 1);
      if (at_rest(sim::kGripper, y) && at_rest(w, y)) {
        if (j.g_slot == Slot::kIdle) start_program(sim::kGripper, p::ProgramKind::kRivet, plate_id, true);
        if (j.w_slot == Slot::kIdle) start_program(w, p::ProgramKind::kWeld, plate_id, false);
      } else {
        if (!at_rest(sim::kGripper, y)) targets[sim::kGripper] = y;
        if (!at_rest(w, y)) targets[w] = y;
      }
      if (j.g_slot == Slot::kRunning && j.w_slot == Slot::kRunning) j.g = GPhase::kCooperating;
      break;
    }
    case GPhase::kCooperating: {
      const auto w = static_cast<std::size_t>(j.coop_welder);
      if (j.g_slot == Slot::kRunning && g.program == p::ProgramKind::kNone) j.g_slot = Slot::kDone;
      if (j.w_slot == Slot::kRunning && live_[w].program == p::ProgramKind::kNone) j.w_slot = Slot::kDone;
      if (j.g_slot == Slot::kDone && j.w_slot == Slot::kDone) {
        complete_plate();
        // G sets off home in the step it is released, as in sim, not one read later.
        if (mode_ == Mode::kRunning && j.g == GPhase::kReturning && !at_rest(sim::kGripper, g_home))
          targets[sim::kGripper] = g_home;
      }
      break;
    }
    case GPhase::kReturning:
      if (at_rest(sim::kGripper, g_home)) {
        j.g = GPhase::kGripping;
        j.g_slot = Slot::kIdle;
        start_program(sim::kGripper, p::ProgramKind::kGrip, ++j.grips, true);
      } else {
        targets[sim::kGripper] = g_home;
      }
      break;
    case GPhase::kFinalReturn: {
      bool all_home = true;
      for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
        const double home = sim::home_position(params, i);
        if (!at_rest(i, home)) {
          all_home = false;
          targets[i] = home;
        }
      }
      if (all_home) {
        finish_job(true);
        return;
      }
      break;
    }
    case GPhase::kCarrying:
    case GPhase::kDone: break;
  }
  // A fault latched above (the record refusing a write) stops the step here: no decision, no move.
  if (!job_ || mode_ != Mode::kRunning) return;

  // The cooperation rule, on the live state, with sim's own function.
  if (j.g == GPhase::kCarrying) {
    const sim::CellState s = live_state();
    if (const auto coop = sim::find_cooperation(params, j.job, s)) {
      j.g = GPhase::kSnapping;
      j.coop_plate = coop->plate;
      j.coop_welder = coop->welder;
      j.g_slot = Slot::kIdle;
      j.w_slot = Slot::kIdle;
      const auto w = static_cast<std::size_t>(coop->welder);
      const std::string& wname = config_.stations[w].name;
      if (auto ec = record_.start_plate(j.id, coop->plate, config_.stations[sim::kGripper].name, wname, j.step)) {
        latch_fault("record", "cannot record the start of plate " + std::to_string(coop->plate) + ": " +
                                  ec.message());
        return;
      }
      (void)record_.add_event(j.id, "plate.start", coop->plate, json{{"welder", wname}, {"step", j.step}}.dump());
      emit({{"event", "plate.start"}, {"job", j.id}, {"plate", coop->plate}, {"welder", wname}});
      const double y = j.job[static_cast<std::size_t>(coop->plate)].y;
      if (!at_rest(sim::kGripper, y)) targets[sim::kGripper] = y;
      if (!at_rest(w, y)) targets[w] = y;
    }
  }

  // The policy decides the agents it is in charge of; every action then passes the separation guard.
  const sim::CellState s = live_state();
  bool any_active = false;
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) any_active = any_active || sim::is_active(s, i);
  if (any_active) {
    sim::Actions actions{};
    controller_->decide(params, j.job, s, actions);
    const sim::Actions before = actions;
    sim::shield_actions(params, j.job, s, actions);
    if (actions != before) ++shield_adjustments_;
    for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
      if (!sim::is_active(s, i)) continue;
      decided[i] = true;
      const double a = std::clamp(actions[i], -1.0, 1.0);
      if (std::abs(a) < 1e-9) continue;
      const sim::TrackRange r = sim::track_range(params, i);
      targets[i] = std::clamp(s.y[i] + a * sim::step_length(params, i), r.min, r.max);
    }
  }
  dispatch(targets, decided);

  const std::uint32_t decide_us = micros_since(decide_start);
  if (decide_latency_us_.size() < kLatencyRing)
    decide_latency_us_.push_back(decide_us);
  else
    decide_latency_us_[decide_latency_next_++ % kLatencyRing] = decide_us;
  const std::uint32_t step_us = micros_since(read_started_);
  if (step_latency_us_.size() < kLatencyRing)
    step_latency_us_.push_back(step_us);
  else
    step_latency_us_[step_latency_next_++ % kLatencyRing] = step_us;
  histograms_.decide.observe(static_cast<double>(decide_us) * 1e-6);
  histograms_.step.observe(static_cast<double>(step_us) * 1e-6);
  last_step_ = {last_read_us_, decide_us, step_us};
  if (step_observer_) step_observer_(last_step_);

  ++j.step;
  if (j.step % kLookaheadEverySteps == 0) run_lookahead(false);
  if (j.step >= params.max_steps) {
    spdlog::error("job {}: not done in {} steps", j.id, params.max_steps);
    finish_job(false);
  }
}

void Cell::dispatch(const std::array<std::optional<double>, sim::kAgentCount>& targets_in,
                    const std::array<bool, sim::kAgentCount>& decided) {
  if (mode_ != Mode::kRunning) return;  // never a move while faulted or paused
  auto targets = targets_in;
  // In transit the two mates of a track move on their own clocks: one may finish its step before
  // the other starts. The worst case of every track is checked with sim's collision rule, and a
  // welder that moves towards its mate holds for a step when it could come under d_safe on the way.
  for (int side = 0; side < 2; ++side) {
    const std::size_t low = sim::low_welder(side);
    const std::size_t high = low + 1;
    auto envelope_collides = [&] {
      sim::CellState e;
      const auto& l = live_[low];
      const auto& h = live_[high];
      e.y[low] = std::max({l.base_y, l.target_y, targets[low].value_or(l.base_y)});
      e.y[high] = std::min({h.base_y, h.target_y, targets[high].value_or(h.base_y)});
      e.y[sim::low_welder(1 - side)] = 0.0;
      e.y[sim::low_welder(1 - side) + 1] = config_.cell.beam_length;
      return sim::has_collision(config_.cell, e);
    };
    if (!envelope_collides()) continue;
    ++transit_holds_;
    if (targets[low] && *targets[low] > live_[low].base_y) targets[low].reset();
    if (envelope_collides() && targets[high] && *targets[high] < live_[high].base_y) targets[high].reset();
    if (envelope_collides()) {
      targets[low].reset();
      targets[high].reset();
      for (std::size_t w : {low, high})
        links_[w]->call(p::StopRequest{}, [](std::error_code, p::Ack) {});
    }
  }
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
    const auto& st = live_[i];
    if (targets[i]) {
      if (*targets[i] == st.target_y && st.target_y != st.base_y) continue;  // already on its way there
      if (*targets[i] == st.base_y && st.target_y == st.base_y) continue;
      const double speed = i == sim::kGripper ? config_.cell.gripper_speed : config_.cell.welder_speed;
      ++moves_sent_;
      links_[i]->call(p::MoveBaseRequest{*targets[i], speed}, [this, i](std::error_code ec, p::MoveBaseReply) {
        if (ec && !is_link_failure(ec) && ec != std::errc::operation_canceled) {
          ++refused_commands_;
          spdlog::debug("{}: move refused: {}", config_.stations[i].name, ec.message());
        }
      });
    } else if (decided[i] && st.target_y != st.base_y) {
      links_[i]->call(p::StopRequest{}, [](std::error_code, p::Ack) {});
    }
  }
}

void Cell::start_program(std::size_t agent, p::ProgramKind kind, std::uint32_t plate_id, bool gripper_slot) {
  ActiveJob& j = *job_;
  Slot& slot = gripper_slot ? j.g_slot : j.w_slot;
  slot = Slot::kSent;
  const std::uint64_t gen = j.generation;
  links_[agent]->call(p::RunProgramRequest{kind, plate_id},
                      [this, agent, kind, gen, gripper_slot](std::error_code ec, p::RunProgramReply) {
                        if (!job_ || job_->generation != gen) return;
                        Slot& sl = gripper_slot ? job_->g_slot : job_->w_slot;
                        if (sl != Slot::kSent) return;
                        if (ec) {
                          if (ec != std::errc::operation_canceled) ++refused_commands_;
                          spdlog::debug("{}: {} refused: {}", config_.stations[agent].name, p::to_string(kind),
                                        ec.message());
                          sl = Slot::kIdle;  // try again next step
                          return;
                        }
                        sl = Slot::kRunning;
                      });
}

void Cell::complete_plate() {
  ActiveJob& j = *job_;
  const int plate = j.coop_plate;
  // Committed before it is reported anywhere.
  const std::string wname = config_.stations[static_cast<std::size_t>(j.coop_welder)].name;
  if (auto ec = record_.finish_plate_with_event(j.id, plate, j.step,
                                                json{{"welder", wname}, {"step", j.step}}.dump())) {
    latch_fault("record", "cannot record plate " + std::to_string(plate) + " done: " + ec.message());
    return;
  }
  j.plates[static_cast<std::size_t>(plate)] = sim::PlateStatus::kDone;
  ++j.plates_done;
  ++plates_completed_;
  spdlog::info("job {}: plate {} done by G and {} at step {} ({}/{})", j.id, plate, wname, j.step, j.plates_done,
               j.job.size());
  emit({{"event", "plate.done"}, {"job", j.id}, {"plate", plate}, {"welder", wname}, {"step", j.step},
        {"plates_done", j.plates_done}, {"plates_total", j.job.size()}});
  j.coop_plate = -1;
  j.coop_welder = -1;
  j.g_slot = Slot::kIdle;
  j.w_slot = Slot::kIdle;
  j.g = sim::pending_plates(j.job, live_state()) > 0 ? GPhase::kReturning : GPhase::kFinalReturn;
}

void Cell::finish_job(bool success) {
  ActiveJob& j = *job_;
  const std::string status = success ? "done" : "failed";
  if (auto ec = record_.finish_job(j.id, status, j.step))
    spdlog::error("job {}: cannot record its end: {}", j.id, ec.message());
  const double dev = j.predicted_steps > 0
                         ? 100.0 * (static_cast<double>(j.step) - j.predicted_steps) / j.predicted_steps
                         : 0.0;
  last_job_ = {{"id", j.id},
               {"status", status},
               {"makespan_steps", j.step},
               {"makespan_s", j.step * config_.cell.dt},
               {"lb_steps", j.lb_steps},
               {"predicted_steps", j.predicted_steps},
               {"predicted_error_pct", dev},
               {"plates", j.job.size()},
               {"controller", controller_->name()}};
  (void)record_.add_event(j.id, "job." + status, -1, last_job_.dump());
  spdlog::info("job {} {}: makespan {} steps (LB {}, predicted {}, {:+.2f}%)", j.id, status, j.step, j.lb_steps,
               j.predicted_steps, dev);
  json ev = last_job_;
  ev["event"] = "job." + status;
  if (success) ++jobs_completed_;
  job_.reset();
  mode_ = Mode::kIdle;
  if (!success) stop_all(false);
  emit(std::move(ev));
}

void Cell::choose_controller_for_job() {
  // The learned model runs only when lookahead says it finishes the job safely; else the planner.
  if (model_) {
    auto learned = make_controller(true);
    const Prediction pr = predict(*learned, live_state());
    if (pr.success) {
      use_learned_ = true;
    } else {
      use_learned_ = false;
      fallback_reason_ = pr.collision ? "lookahead predicts a collision" : "lookahead predicts a timeout";
      spdlog::warn("job {}: {} with the model; the planner decides", job_->id, fallback_reason_);
    }
  }
  controller_ = make_controller(use_learned_);
}

Prediction Cell::predict(sim::Controller& controller, const sim::CellState& state) const {
  sim::Environment env(config_.cell);
  env.restore(job_->job, state);
  controller.reset(config_.cell, job_->job, state);
  while (!env.done()) {
    sim::Actions a{};
    controller.decide(config_.cell, env.job(), env.state(), a);
    sim::shield_actions(config_.cell, env.job(), env.state(), a);
    (void)env.step(a);
  }
  const sim::EpisodeResult r = env.result();
  return {r.success, r.collision, r.timeout, r.makespan_steps};
}

void Cell::run_lookahead(bool at_start) {
  if (!job_) return;
  ++lookaheads_;
  auto copy = make_controller(use_learned_);
  const Prediction pr = predict(*copy, live_state());
  if (at_start) job_->predicted_steps = pr.makespan_steps;
  job_->eta_makespan_steps = pr.makespan_steps;
  if (!pr.success && use_learned_) {
    use_learned_ = false;
    fallback_reason_ = pr.collision ? "lookahead predicts a collision" : "lookahead predicts a timeout";
    spdlog::warn("job {}: {} with the model at step {}; the planner takes over", job_->id, fallback_reason_,
                 job_->step);
    controller_ = make_controller(false);
    controller_->reset(config_.cell, job_->job, live_state());
  }
}

CommandReply Cell::start_job(const sim::Job& job, std::optional<std::uint64_t> seed) {
  if (job_) return CommandReply::failure("a job is active (job " + std::to_string(job_->id) + ")");
  if (mode_ == Mode::kFault) return CommandReply::failure("a fault is latched: reset first");
  if (auto err = sim::check_job(job, config_.cell)) return CommandReply::failure("bad job: " + *err);
  ActiveJob j;
  j.job = job;
  j.seed = seed;
  j.lb_steps = sim::lower_bound_steps(config_.cell, job);
  j.g = GPhase::kReturning;
  j.generation = ++job_generation_;
  job_ = std::move(j);
  choose_controller_for_job();
  run_lookahead(true);
  std::int64_t id = 0;
  if (auto ec = record_.create_job(job, seed, job_->lb_steps, job_->predicted_steps, controller_->name(), id)) {
    job_.reset();
    return CommandReply::failure("cannot record the job: " + ec.message());
  }
  job_->id = id;
  controller_->reset(config_.cell, job_->job, live_state());
  mode_ = Mode::kRunning;
  (void)record_.add_event(id, "job.start", -1, job.to_json().dump());
  spdlog::info("job {}: {} plates, LB {} steps, predicted {} steps, controller {}", id, job.size(), job_->lb_steps,
               job_->predicted_steps, controller_->name());
  emit({{"event", "job.start"}, {"job", id}, {"plates", job.size()}, {"predicted_steps", job_->predicted_steps}});
  return CommandReply::success({{"job", id},
                                {"plates", job.size()},
                                {"lb_steps", job_->lb_steps},
                                {"predicted_steps", job_->predicted_steps},
                                {"controller", controller_->name()}});
}

CommandReply Cell::pause() {
  if (mode_ != Mode::kRunning || !job_) return CommandReply::failure("no running job");
  mode_ = Mode::kPaused;
  stop_all(true);
  (void)record_.add_event(job_->id, "job.pause", -1, "");
  emit({{"event", "job.pause"}, {"job", job_->id}});
  return CommandReply::success();
}

CommandReply Cell::resume() {
  if (mode_ == Mode::kFault) return CommandReply::failure("a fault is latched: reset first");
  if (mode_ == Mode::kRunning) return CommandReply::failure("already running");
  if (mode_ == Mode::kIdle) return CommandReply::failure("no paused job");
  mode_ = Mode::kRunning;
  set_operational_all();
  if (job_) {
    controller_->reset(config_.cell, job_->job, live_state());
    (void)record_.add_event(job_->id, "job.resume", -1, "");
    emit({{"event", "job.resume"}, {"job", job_->id}});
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
    if (live_[i].state == p::StationState::kFault)
      links_[i]->call(p::ResetFaultRequest{}, [](std::error_code, p::TransitionReply) {});
  }
  if (auto ec = record_.clear_faults()) spdlog::error("cannot record the reset: {}", ec.message());
  (void)record_.add_event(job_ ? job_->id : 0, "fault.reset", -1, fault_.dump());
  fault_ = nullptr;
  // A job stays paused until resume; an idle cell is enabled again at once.
  mode_ = job_ ? Mode::kPaused : Mode::kIdle;
  if (mode_ == Mode::kIdle) set_operational_all();
  emit({{"event", "fault.reset"}});
  return CommandReply::success({{"state", to_string(mode_)}});
}

void Cell::external_alert(const std::string& source, const std::string& message) {
  latch_fault("alert", source + ": " + message);
}

void Cell::latch_fault(const std::string& code, const std::string& message) {
  stop_all(true);
  if (mode_ == Mode::kFault) {
    spdlog::warn("fault (already latched): {}: {}", code, message);
    return;
  }
  mode_before_fault_ = mode_;
  mode_ = Mode::kFault;
  ++faults_latched_;
  ++faults_by_kind_[code];
  std::int64_t id = 0;
  const std::int64_t job = job_ ? job_->id : 0;
  if (auto ec = record_.add_fault(job, code, message, id)) spdlog::error("cannot record the fault: {}", ec.message());
  fault_ = {{"id", id}, {"code", code}, {"message", message}};
  spdlog::error("FAULT {}: {}: all motion stopped", code, message);
  emit({{"event", "fault"}, {"code", code}, {"message", message}, {"job", job}});
}

void Cell::stop_all(bool to_safe) {
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
    links_[i]->cancel_queued_motion();  // a move queued this step must not follow the stop
    if (!links_[i]->up()) continue;
    links_[i]->call(p::StopRequest{}, [](std::error_code, p::Ack) {});
    if (to_safe && live_[i].state != p::StationState::kFault)
      links_[i]->call(p::SetStateRequest{p::StationState::kSafe}, [](std::error_code, p::TransitionReply) {});
  }
}

void Cell::set_operational_all() {
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
    if (!links_[i]->up() || live_[i].state == p::StationState::kFault) continue;
    op_requested_[i] = true;
    links_[i]->call(p::SetStateRequest{p::StationState::kOperational},
                    [this, i](std::error_code, p::TransitionReply) { op_requested_[i] = false; });
  }
}

void Cell::on_link_up(std::size_t i, const p::StateReply& st) {
  // A station whose clock went back was restarted: a program it was running is lost, not done.
  const bool restarted = seen_[i] && st.station_time_us < live_[i].station_time_us;
  live_[i] = st;
  if (restarted && job_) forget_lost_programs(i);
  if (st.state == p::StationState::kFault && mode_ != Mode::kFault)
    latch_fault("station_fault", config_.stations[i].name + ": " + std::string(p::to_string(st.fault)));
  if ((mode_ == Mode::kIdle || mode_ == Mode::kRunning) && st.state == p::StationState::kSafe) {
    op_requested_[i] = true;
    links_[i]->call(p::SetStateRequest{p::StationState::kOperational},
                    [this, i](std::error_code, p::TransitionReply) { op_requested_[i] = false; });
  }
  emit({{"event", "link.up"}, {"station", config_.stations[i].name}});
}

void Cell::forget_lost_programs(std::size_t i) {
  ActiveJob& j = *job_;
  const bool coop = j.g == GPhase::kSnapping || j.g == GPhase::kCooperating;
  bool lost = false;
  if (i == sim::kGripper && (j.g_slot == Slot::kSent || j.g_slot == Slot::kRunning)) {
    j.g_slot = Slot::kIdle;  // grip again at home, or rivet again at the plate
    lost = true;
  }
  if (coop && static_cast<int>(i) == j.coop_welder && (j.w_slot == Slot::kSent || j.w_slot == Slot::kRunning)) {
    j.w_slot = Slot::kIdle;
    lost = true;
  }
  if (lost && j.g == GPhase::kCooperating) j.g = GPhase::kSnapping;  // meet at the plate and start again
  if (lost) {
    j.generation = ++job_generation_;  // replies of the lost programs are stale
    spdlog::warn("job {}: station {} restarted; its program is run again", j.id, config_.stations[i].name);
  }
}

void Cell::on_link_down(std::size_t i, std::error_code ec) {
  const std::string& name = config_.stations[i].name;
  emit({{"event", "link.down"}, {"station", name}, {"error", ec.message()}});
  if (stopping_) return;
  // A lost link during a job may leave a robot moving: the whole cell stops.
  if (job_ && mode_ != Mode::kIdle) latch_fault("link_lost", name + ": " + ec.message());
}

void Cell::emit(json event) {
  event["t"] = unix_now();
  if (events_) events_(event);
}

void Cell::shutdown(std::function<void()> done) {
  stopping_ = true;
  timer_.cancel();
  auto remaining = std::make_shared<int>(0);
  auto finish = std::make_shared<std::function<void()>>(std::move(done));
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
    if (!links_[i]->up()) continue;
    ++*remaining;
    links_[i]->call(p::StopRequest{}, [](std::error_code, p::Ack) {});
    links_[i]->call(p::SetStateRequest{p::StationState::kSafe},
                    [remaining, finish](std::error_code, p::TransitionReply) {
                      if (--*remaining == 0 && *finish) (*finish)();
                    });
  }
  if (*remaining == 0) boost::asio::post(io_, [finish] { if (*finish) (*finish)(); });
}

std::array<Cell::RobotView, sim::kAgentCount> Cell::robots() const {
  std::array<RobotView, sim::kAgentCount> r{};
  for (std::size_t i = 0; i < sim::kAgentCount; ++i)
    r[i] = {live_[i].base_y, live_[i].joints, live_[i].state, links_[i]->up()};
  return r;
}

json Cell::status() const {
  json robots = json::array();
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
    const auto& st = live_[i];
    robots.push_back({{"name", config_.stations[i].name},
                      {"link", links_[i]->up() ? "up" : "down"},
                      {"state", seen_[i] || links_[i]->up() ? std::string(p::to_string(st.state)) : "unknown"},
                      {"y", st.base_y},
                      {"target_y", st.target_y},
                      {"program", std::string(p::to_string(st.program))},
                      {"joints", st.joints}});
  }
  json j = {{"state", to_string(mode_)},
            {"fault", fault_},
            {"controller", controller_->name()},
            {"time_scale", config_.time_scale},
            {"beam_length", config_.cell.beam_length},
            {"dt", config_.cell.dt},
            {"robots", robots},
            {"last_job", last_job_},
            {"latency",
             {{"read_five", percentiles(read_latency_us_)},
              {"decide", percentiles(decide_latency_us_)},
              {"step", percentiles(step_latency_us_)}}}};
  if (job_) {
    const ActiveJob& a = *job_;
    int in_progress = a.coop_plate >= 0 ? 1 : 0;
    const double step_s = config_.cell.dt;
    const int remaining = std::max(0, a.eta_makespan_steps - a.step);
    const sim::CellState live = live_state();  // the cooperation's plate counts as in progress
    json plates = json::array();
    for (std::size_t p = 0; p < a.job.size(); ++p) {
      const sim::PlateStatus ps = live.plates[p];
      plates.push_back({{"y", a.job[p].y},
                        {"side", a.job[p].side},
                        {"status", ps == sim::PlateStatus::kDone         ? "done"
                                   : ps == sim::PlateStatus::kInProgress ? "in_progress"
                                                                         : "pending"}});
    }
    j["job"] = {{"id", a.id},
                {"plates_total", a.job.size()},
                {"plates_done", a.plates_done},
                {"plates_in_progress", in_progress},
                {"plates_pending", static_cast<int>(a.job.size()) - a.plates_done - in_progress},
                {"step", a.step},
                {"lb_steps", a.lb_steps},
                {"predicted_steps", a.predicted_steps},
                {"eta_makespan_steps", a.eta_makespan_steps},
                {"eta_s", remaining * step_s / config_.time_scale},
                {"gripper_phase", to_string_phase(live.gripper_phase)},
                {"plates", plates}};
  } else {
    j["job"] = nullptr;
  }
  if (!fallback_reason_.empty()) j["controller_fallback"] = fallback_reason_;
  return j;
}

json Cell::metrics() const {
  json links = json::array();
  for (const auto& l : links_)
    links.push_back({{"name", l->name()},
                     {"up", l->up()},
                     {"connects", l->connects()},
                     {"failures", l->failures()},
                     {"frames_sent", l->frames_sent()},
                     {"motion_cancelled", l->motion_cancelled()},
                     {"frames_received", l->frames_received()},
                     {"frames_rejected",
                      {{"stale", l->stale_replies()}, {"unknown", l->unknown_replies()}, {"malformed", l->bad_frames()}}}});
  json faults = json::object();
  for (const auto& [code, n] : faults_by_kind_) faults[code] = n;
  return {{"loop_steps", loop_steps_},
          {"overruns", overruns_},
          {"late_periods", late_periods_},
          {"transit_holds", transit_holds_},
          {"shield_adjustments", shield_adjustments_},
          {"watchdog_recoveries", watchdog_recoveries_},
          {"refused_commands", refused_commands_},
          {"moves_sent", moves_sent_},
          {"plates_completed", plates_completed_},
          {"jobs_completed", jobs_completed_},
          {"faults_latched", faults_latched_},
          {"faults_by_kind", faults},
          {"lookaheads", lookaheads_},
          {"links", links},
          {"latency",
             {{"read_five", percentiles(read_latency_us_)},
              {"decide", percentiles(decide_latency_us_)},
              {"step", percentiles(step_latency_us_)}}}};
}

json Cell::history(int limit) {
  json out = json::array();
  for (const auto& row : record_.history(limit)) out.push_back(row.to_json());
  return out;
}

}  // namespace hbeam::daemon
