// The active job apart from the loop: a fresh job, one found unfinished in the record after a
// restart (a plate in progress is pending again, never done twice) and its status object.
#include "hbeam/daemon/active_job.hpp"

#include <gtest/gtest.h>

#include "hbeam/daemon/cell_counters.hpp"
#include "hbeam/sim/cell_rules.hpp"
#include "hbeam/sim/job_generator.hpp"

namespace hbeam::daemon {
namespace {

JobRow row_of(const sim::Job& job) {
  JobRow row;
  row.id = 42;
  row.status = "running";
  row.lb_steps = 300;
  row.predicted_steps = 310;
  for (std::size_t i = 0; i < job.size(); ++i) {
    PlateRow p;
    p.index = static_cast<int>(i);
    p.plate = job[i];
    p.status = "pending";
    row.plates.push_back(p);
  }
  return row;
}

TEST(ActiveJob, AFreshJobHasEveryPlatePendingAndTheUnusedSlotsDone) {
  const sim::CellParams params;
  const sim::Job job = sim::generate_job(5, 3, params);
  const ActiveJob j = ActiveJob::fresh(job, 3, params);
  EXPECT_EQ(j.lb_steps, sim::lower_bound_steps(params, job));
  EXPECT_EQ(j.seed, 3U);
  for (std::size_t i = 0; i < sim::kMaxPlates; ++i)
    EXPECT_EQ(j.plates[i], i < 5 ? sim::PlateStatus::kPending : sim::PlateStatus::kDone) << i;
  EXPECT_EQ(j.start.plates, j.plates);
  EXPECT_EQ(j.progress_figures(params.dt, 10.0).plates_total, 5);
}

TEST(ActiveJob, AfterARestartAPlateInProgressIsPendingAgainAndNamed) {
  const sim::CellParams params;
  const sim::Job job = sim::generate_job(4, 8, params);
  JobRow row = row_of(job);
  row.plates[0].status = "done";
  row.plates[0].done_step = 120;
  row.plates[2].status = "done";
  row.plates[2].done_step = 250;
  row.plates[3].status = "in_progress";
  std::vector<int> lost;
  const ActiveJob j = ActiveJob::resumed(row, lost);
  EXPECT_EQ(j.id, 42);
  EXPECT_EQ(j.plates_done, 2);
  EXPECT_EQ(j.step, 250) << "the job's cell time goes on from its last plate done";
  EXPECT_EQ(lost, std::vector<int>{3});
  EXPECT_EQ(j.plates[0], sim::PlateStatus::kDone);
  EXPECT_EQ(j.plates[1], sim::PlateStatus::kPending);
  EXPECT_EQ(j.plates[3], sim::PlateStatus::kPending);
  EXPECT_EQ(j.start.plates_done, 2);
  EXPECT_EQ(j.predicted_steps, 310);
}

TEST(ActiveJob, APlateRowOutsideTheJobIsIgnored) {
  const sim::CellParams params;
  JobRow row = row_of(sim::generate_job(2, 1, params));
  PlateRow bad;
  bad.index = 7;  // beyond the job's rows (a damaged record)
  bad.status = "done";
  row.plates.push_back(bad);
  bad.index = -1;
  row.plates.push_back(bad);
  std::vector<int> lost;
  const ActiveJob j = ActiveJob::resumed(row, lost);
  EXPECT_EQ(j.plates_done, 0);
  EXPECT_TRUE(lost.empty());
}

TEST(ActiveJob, StatusShowsThePlatesAsConfirmedAndTheEtaInWallSeconds) {
  const sim::CellParams params;
  ActiveJob j = ActiveJob::fresh(sim::generate_job(3, 2, params), std::nullopt, params);
  j.id = 7;
  j.plates[1] = sim::PlateStatus::kInProgress;
  j.in_progress_plate = 1;
  j.eta_makespan_steps = 200;  // no plan yet: all of it remains
  const nlohmann::json s = j.status_json(params.dt, 20.0);
  EXPECT_EQ(s["id"], 7);
  EXPECT_EQ(s["plates_in_progress"], 1);
  EXPECT_EQ(s["plates_pending"], 2);
  EXPECT_EQ(s["plates"][1]["status"], "in_progress");
  EXPECT_EQ(s["planning"], true);
  EXPECT_DOUBLE_EQ(s["eta_s"].get<double>(), 200 * params.dt / 20.0);
  EXPECT_EQ(s["gripper_phase"], "gripping");
}

TEST(CellCounters, EveryCounterAndEachFaultKindIsReported) {
  CellCounters c;
  c.overruns = 2;
  c.faults_by_kind["estop"] = 3;
  const nlohmann::json j = c.to_json();
  EXPECT_EQ(j["overruns"], 2);
  EXPECT_EQ(j["faults_by_kind"]["estop"], 3);
  EXPECT_EQ(j.size(), 15U);
  const nlohmann::json l = StepLatencies{}.to_json();
  EXPECT_EQ(l["step"]["count"], 0);
}

}  // namespace
}  // namespace hbeam::daemon
