#include "hbeam/daemon/cell_counters.hpp"

namespace hbeam::daemon {

using nlohmann::json;

json CellCounters::to_json() const {
  json faults = json::object();
  for (const auto& [code, n] : faults_by_kind) faults[code] = n;
  return {{"loop_steps", loop_steps},
          {"overruns", overruns},
          {"late_periods", late_periods},
          {"transit_holds", transit_holds},
          {"watchdog_recoveries", watchdog_recoveries},
          {"refused_commands", refused_commands},
          {"moves_sent", moves_sent},
          {"plates_completed", plates_completed},
          {"jobs_completed", jobs_completed},
          {"faults_latched", faults_latched},
          {"faults_by_kind", faults},
          {"held_steps", held_steps},
          {"plan_waits", plan_waits},
          {"catch_up_steps", catch_up_steps},
          {"resyncs", resyncs}};
}

namespace {

json summary_json(const LatencyRing::Summary& s) {
  if (s.count == 0) return {{"count", 0}};
  return {{"count", s.count}, {"p50_us", s.p50_us}, {"p99_us", s.p99_us}, {"max_us", s.max_us}};
}

}  // namespace

json StepLatencies::to_json() const {
  return {{"read_five", summary_json(read_five.summary())},
          {"decide", summary_json(decide.summary())},
          {"step", summary_json(step.summary())}};
}

}  // namespace hbeam::daemon
