// libFuzzer harness for the job-file loader (parse_jobs_text) with the default cell.
//
// Checks, on arbitrary text: parsing never throws and never crashes; it either fails with a message
// or returns jobs that check_job accepts, that re-serialise and parse back to the same plates, and
// that the environment runs under the fixed policy for a bounded number of steps without trouble.

#include <cstddef>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <string_view>

#include "hbeam/sim/cell_params.hpp"
#include "hbeam/sim/environment.hpp"
#include "hbeam/sim/fixed_policy.hpp"
#include "hbeam/sim/job.hpp"

namespace {

void check(bool ok) {
  if (!ok) __builtin_trap();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  namespace sim = hbeam::sim;
  static const sim::CellParams params;
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  const sim::JobParseResult parsed = sim::parse_jobs_text(text, params);
  if (!parsed.ok()) {
    check(parsed.jobs.empty());
    return 0;
  }
  check(!parsed.jobs.empty());
  for (const sim::Job& job : parsed.jobs) {
    check(!sim::check_job(job, params).has_value());
    const sim::JobParseResult again = sim::parse_jobs(job.to_json(), params);
    check(again.ok() && again.jobs.size() == 1 && again.jobs[0].size() == job.size());
    for (std::size_t i = 0; i < job.size(); ++i) {
      check(again.jobs[0][i].side == job[i].side && again.jobs[0][i].y == job[i].y);
    }
    sim::Environment env(params);
    env.reset(job);
    sim::FixedPolicy policy;
    policy.reset(params, job, env.state());
    sim::Actions actions{};
    for (int step = 0; step < 200; ++step) {
      policy.decide(params, job, env.state(), actions);
      if (env.step(actions).done) break;
    }
  }
  return 0;
}
