// The production cycle against ideal stations (StationModel stepped in lockstep, no network): the
// plan's plate start and done steps are the simulator's, every job of 1-16 plates finishes, and the
// jobs that stalled live before the cycle (issue 13) finish too.

#include "hbeam/daemon/production_cycle.hpp"

#include <gtest/gtest.h>

#include <map>
#include <memory>
#include <vector>

#include "hbeam/daemon/daemon_config.hpp"
#include "hbeam/daemon/emulated_stations.hpp"
#include "hbeam/policy/learned_controller.hpp"
#include "hbeam/sim/cell_rules.hpp"
#include "hbeam/sim/environment.hpp"
#include "hbeam/sim/job_generator.hpp"
#include "hbeam/sim/lowest_first_policy.hpp"
#include "hbeam/sim/planner.hpp"
#include "hbeam/station/station_model.hpp"

namespace hbeam::daemon {
namespace {

namespace p = hbeam::protocol;

// Plate start and done steps of one run, by plate.
struct Timeline {
  std::map<int, int> start;
  std::map<int, int> done;
  int makespan = 0;
  bool finished = false;
};

Timeline simulate(const sim::CellParams& params, const sim::Job& job, sim::Controller& controller) {
  sim::Environment env(params);
  env.reset(job);
  controller.reset(params, job, env.state());
  Timeline t;
  while (!env.done()) {
    const sim::CellState before = env.state();
    sim::Actions a{};
    controller.decide(params, job, before, a);
    (void)sim::shield_actions(params, job, before, a);
    (void)env.step(a);
    for (std::size_t i = 0; i < job.size(); ++i) {
      if (before.plates[i] == sim::PlateStatus::kPending && env.state().plates[i] != sim::PlateStatus::kPending)
        t.start[static_cast<int>(i)] = env.state().step;
      if (before.plates[i] != sim::PlateStatus::kDone && env.state().plates[i] == sim::PlateStatus::kDone)
        t.done[static_cast<int>(i)] = env.state().step;
    }
  }
  t.finished = env.result().success;
  t.makespan = env.state().step;
  return t;
}

// The five stations as StationModels, OPERATIONAL; commands take effect in the next station step.
// lag: the stations run this many steps behind the cycle's commands (a command that arrives just
// after a station's step).
Timeline run_live(const sim::CellParams& params, const sim::Job& job, sim::Controller& controller, int lag = 0) {
  DaemonConfig cfg;
  cfg.cell = params;
  std::vector<station::StationModel> stations;
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
    station::StationModel m(emulated_station_config(cfg, i));
    EXPECT_FALSE(m.request_state(p::StationState::kSafe));
    EXPECT_FALSE(m.request_state(p::StationState::kOperational));
    stations.push_back(std::move(m));
  }
  ProductionCycle cycle(params, job, sim::initial_state(params, job));
  controller.reset(params, job, cycle.state());
  std::vector<std::array<StationIntent, sim::kAgentCount>> in_flight;
  Timeline t;
  for (int tick = 0; tick < params.max_steps + 50 && !cycle.finished(); ++tick) {
    std::array<StationView, sim::kAgentCount> views{};
    for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
      const auto& m = stations[i];
      views[i] = {m.base_y(), m.target_y(), m.program(), m.program_step()};
    }
    const CycleStep r = cycle.step(views, controller, 1);
    EXPECT_FALSE(r.collision) << "tick " << tick;
    EXPECT_LT(r.lost_agent, 0) << "tick " << tick << ": station " << r.lost_agent << " follows no plan state"
                               << [&] {
                                    if (r.lost_agent < 0) return std::string();
                                    const auto a = static_cast<std::size_t>(r.lost_agent);
                                    const auto& st = cycle.state();
                                    return " (plan y " + std::to_string(st.y[a]) + " phase " +
                                           std::to_string(static_cast<int>(st.gripper_phase)) + "/" +
                                           std::to_string(st.phase_steps) + ", station y " +
                                           std::to_string(views[a].y) + " target " + std::to_string(views[a].target_y) +
                                           " program " + std::to_string(static_cast<int>(views[a].program)) + ")";
                                  }();
    if (r.lost_agent >= 0 || r.collision) break;
    for (std::size_t e = 0; e < r.event_count; ++e) {
      const CycleEvent& ev = r.events[e];
      if (ev.kind == CycleEvent::Kind::kPlateStart) t.start[ev.plate] = ev.plan_step;
      if (ev.kind == CycleEvent::Kind::kPlateDone) t.done[ev.plate] = ev.plan_step;
      if (ev.kind == CycleEvent::Kind::kJobDone) t.makespan = ev.plan_step;
    }
    in_flight.push_back(r.intents);
    if (static_cast<int>(in_flight.size()) > lag) {
      const auto intents = in_flight.front();
      in_flight.erase(in_flight.begin());
      for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
        auto& m = stations[i];
        m.feed_watchdog();
        const double speed = i == sim::kGripper ? params.gripper_speed : params.welder_speed;
        if (intents[i].move_to) {
          EXPECT_FALSE(m.move_base(*intents[i].move_to, speed)) << "tick " << tick;
        }
        if (intents[i].program) {
          EXPECT_FALSE(m.run_program(*intents[i].program, intents[i].plate_id)) << "tick " << tick;
        }
      }
    }
    for (auto& m : stations) {
      m.feed_watchdog();
      m.step();
    }
  }
  t.finished = cycle.finished();
  return t;
}

void expect_same(const Timeline& sim_t, const Timeline& live, const std::string& what) {
  ASSERT_TRUE(sim_t.finished) << what;
  ASSERT_TRUE(live.finished) << what;
  EXPECT_EQ(live.start, sim_t.start) << what;
  EXPECT_EQ(live.done, sim_t.done) << what;
  EXPECT_EQ(live.makespan, sim_t.makespan) << what;
}

TEST(ProductionCycle, IdealStationsGiveTheSimulatorsPlateStepsForEveryRule) {
  const sim::CellParams params;
  for (int plates = 1; plates <= 16; ++plates) {
    for (std::uint64_t seed = 1; seed <= 3; ++seed) {
      const sim::Job job = sim::generate_job(static_cast<std::size_t>(plates), seed, params);
      sim::LowestFirstPolicy a, b;
      expect_same(simulate(params, job, a), run_live(params, job, b),
                  "lowest-first, " + std::to_string(plates) + " plates, seed " + std::to_string(seed));
      sim::Planner c, d;
      expect_same(simulate(params, job, c), run_live(params, job, d),
                  "planner, " + std::to_string(plates) + " plates, seed " + std::to_string(seed));
    }
  }
}

// The stations one step behind the commands (the phase of their clocks against the loop's): the
// plan waits for them where they matter, and the job still ends on time within that one step.
TEST(ProductionCycle, StationsAStepBehindStillFinishEveryJob) {
  const sim::CellParams params;
  for (int plates = 1; plates <= 16; plates += 3) {
    const sim::Job job = sim::generate_job(static_cast<std::size_t>(plates), 5, params);
    sim::Planner a, b;
    const Timeline s = simulate(params, job, a);
    const Timeline l = run_live(params, job, b, 1);
    ASSERT_TRUE(l.finished) << plates << " plates";
    EXPECT_EQ(l.done.size(), static_cast<std::size_t>(plates));
    EXPECT_LE(l.makespan, s.makespan + plates * 3 + 2) << plates << " plates";
  }
}

std::unique_ptr<sim::Controller> shipped_model() {
  const std::string path = std::string(HBEAM_MODELS_DIR) + "/rmappo.hbm";
  return policy::LearnedController::from_file(path);
}

// The jobs that stalled live before: a plate within d_safe of a welder's track end with another
// welder's plate beyond it (issue 13: 8 plates seed 7 and 8, 9 seed 8, 10 seed 9), with the shipped
// model, and a sweep of 1-16 plates.
TEST(ProductionCycle, TheShippedModelLiveMatchesTheSimulatorOnTheJobsThatStalled) {
  const sim::CellParams params;
  const std::vector<std::pair<int, std::uint64_t>> jobs = {{8, 7}, {8, 8}, {9, 8}, {10, 9}};
  for (const auto& [plates, seed] : jobs) {
    const sim::Job job = sim::generate_job(static_cast<std::size_t>(plates), seed, params);
    auto a = shipped_model();
    auto b = shipped_model();
    expect_same(simulate(params, job, *a), run_live(params, job, *b),
                "rmappo, " + std::to_string(plates) + " plates, seed " + std::to_string(seed));
  }
  for (int plates = 1; plates <= 16; ++plates) {
    const sim::Job job = sim::generate_job(static_cast<std::size_t>(plates), 100 + static_cast<std::uint64_t>(plates), params);
    auto a = shipped_model();
    auto b = shipped_model();
    const Timeline s = simulate(params, job, *a);
    if (!s.finished) continue;  // the model's own failure is the lookahead's business, not the cycle's
    expect_same(s, run_live(params, job, *b), "rmappo, " + std::to_string(plates) + " plates");
  }
}

// Plates within 0.3 m of a welder's track end with another plate beyond it, on both beams and at
// both ends: the snap would bring the mates under d_safe unless the shield moves one aside first.
TEST(ProductionCycle, PlatesAtTheTrackEndsFinishLiveAsInTheSimulator) {
  const sim::CellParams params;
  const std::vector<std::vector<sim::Plate>> jobs = {
      {{1, 6.98}, {1, 7.55}},
      {{1, 6.75}, {1, 7.9}, {0, 6.9}, {0, 7.3}},
      {{0, 1.05}, {0, 0.2}, {1, 1.2}, {1, 0.75}},
      {{1, 6.98}, {1, 7.55}, {0, 6.72}, {0, 7.95}, {1, 1.1}, {1, 0.3}, {0, 3.0}, {1, 4.0}},
  };
  for (std::size_t n = 0; n < jobs.size(); ++n) {
    const sim::Job job(jobs[n]);
    for (int who = 0; who < 2; ++who) {
      std::unique_ptr<sim::Controller> a, b;
      if (who == 0) {
        a = shipped_model();
        b = shipped_model();
      } else {
        a = std::make_unique<sim::Planner>();
        b = std::make_unique<sim::Planner>();
      }
      const Timeline s = simulate(params, job, *a);
      if (!s.finished) continue;
      expect_same(s, run_live(params, job, *b), "job " + std::to_string(n) + (who == 0 ? " rmappo" : " planner"));
    }
  }
}

TEST(ProductionCycle, AStationReBasedAwayFromItsProgramsPlaceIsSentThere) {
  // A watchdog trip stopped G 0.2 m short of the stack while the plan already had it gripping: the
  // resync keeps the plan's place for a timed phase, so G must be sent there, or it never arrives
  // and the plan waits until the cell stops with not_following (seen live under load).
  const sim::CellParams params;
  const sim::Job job = sim::generate_job(6, 3, params);
  sim::LowestFirstPolicy rule;
  sim::CellState gripping = sim::initial_state(params, job);
  gripping.phase_steps = params.grip_steps - 3;  // near the grip's end: taken as done early, not lost
  ProductionCycle cycle(params, job, gripping);
  rule.reset(params, job, cycle.state());
  ASSERT_EQ(cycle.state().gripper_phase, sim::GripperPhase::kGripping);
  std::array<StationView, sim::kAgentCount> views{};
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
    const double home = sim::home_position(params, i);
    views[i] = {home, home, p::ProgramKind::kNone, 0};
  }
  const double stack = cycle.state().y[sim::kGripper];
  views[sim::kGripper] = {stack + 0.2, stack + 0.2, p::ProgramKind::kNone, 0};
  cycle.resync(views);
  const CycleStep r = cycle.step(views, rule, 1);
  const StationIntent& g = r.intents[sim::kGripper];
  ASSERT_TRUE(g.move_to.has_value()) << "G is not sent back to the stack";
  EXPECT_DOUBLE_EQ(*g.move_to, stack);
}

}  // namespace
}  // namespace hbeam::daemon
