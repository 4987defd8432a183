// libFuzzer harness for the cell-parameter loader (CellParams::from_json on parsed JSON text).
//
// Checks, on arbitrary text: malformed JSON and bad values are reported as exceptions of the two
// documented kinds only (nlohmann's parse_error, sim::ConfigError); accepted parameters validate,
// round-trip through to_json exactly, and give an environment that resets and steps.

#include <cstddef>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <string_view>

#include "hbeam/sim/cell_params.hpp"
#include "hbeam/sim/environment.hpp"
#include "hbeam/sim/job.hpp"

namespace {

void check(bool ok) {
  if (!ok) __builtin_trap();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  namespace sim = hbeam::sim;
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  const nlohmann::json json = nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (json.is_discarded()) return 0;
  sim::CellParams params;
  try {
    params = sim::CellParams::from_json(json);
  } catch (const sim::ConfigError&) {
    return 0;
  }
  params.validate();  // an accepted file is valid: a throw here escapes and is a finding
  check(sim::CellParams::from_json(params.to_json()).to_json() == params.to_json());
  // One plate in the middle of beam 0, if the welders' ranges allow it.
  const auto job = sim::parse_jobs_text(
      R"({"plates": [{"side": 0, "y": )" + std::to_string(params.beam_length / 2.0) + "}]}", params);
  if (!job.ok()) return 0;
  sim::Environment env(params);
  env.reset(job.jobs[0]);
  sim::Actions actions{};
  for (int step = 0; step < 50; ++step) {
    if (env.step(actions).done) break;
  }
  return 0;
}
