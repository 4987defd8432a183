#include "hbeam/sim/job.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>

#include "hbeam/sim/cell_rules.hpp"

namespace hbeam::sim {
namespace {

std::string metres(double value) {
  std::ostringstream out;
  out << value;
  return out.str();
}

// Parses one {"plates": [...]} object; `where` prefixes messages when the file holds several jobs.
std::optional<std::string> parse_one(const nlohmann::json& json, const CellParams& params,
                                     const std::string& where, Job& job) {
  if (!json.is_object()) return where + "a job must be a JSON object with a \"plates\" array";
  for (const auto& [key, value] : json.items()) {
    if (key != "plates") return where + "unknown key '" + key + "' in job";
  }
  const auto plates = json.find("plates");
  if (plates == json.end() || !plates->is_array()) return where + "a job must have a \"plates\" array";
  if (plates->size() > static_cast<std::size_t>(params.max_plates)) {
    return where + "job has " + std::to_string(plates->size()) + " plates (maximum " +
           std::to_string(params.max_plates) + ")";
  }
  std::size_t index = 0;
  for (const auto& plate : *plates) {
    const std::string name = where + "plate " + std::to_string(index);
    if (!plate.is_object()) return name + ": must be an object {\"side\": 0|1, \"y\": metres}";
    for (const auto& [key, value] : plate.items()) {
      if (key != "side" && key != "y") return name + ": unknown key '" + key + "'";
    }
    const auto side = plate.find("side");
    const auto y = plate.find("y");
    if (side == plate.end() || !side->is_number_integer()) return name + ": side must be 0 or 1";
    const auto side_value = side->get<long long>();
    if (side_value != 0 && side_value != 1)
      return name + ": side must be 0 or 1 (got " + std::to_string(side_value) + ")";
    if (y == plate.end() || !y->is_number()) return name + ": y must be a number of metres";
    job.push_back(Plate{static_cast<int>(side_value), y->get<double>()});
    ++index;
  }
  if (auto error = check_job(job, params)) return where + *error;
  return std::nullopt;
}

}  // namespace

Job::Job(std::span<const Plate> plates) {
  for (const auto& p : plates) push_back(p);
}

void Job::push_back(const Plate& plate) {
  if (count_ == kMaxPlates)
    throw std::length_error("a job holds at most " + std::to_string(kMaxPlates) + " plates");
  plates_[count_++] = plate;
}

nlohmann::json Job::to_json() const {
  nlohmann::json plates = nlohmann::json::array();
  for (const auto& p : this->plates()) plates.push_back({{"side", p.side}, {"y", p.y}});
  return {{"plates", plates}};
}

std::optional<std::string> check_job(const Job& job, const CellParams& params) {
  if (job.empty()) return "job has no plates";
  if (job.size() > static_cast<std::size_t>(params.max_plates)) {
    return "job has " + std::to_string(job.size()) + " plates (maximum " + std::to_string(params.max_plates) +
           ")";
  }
  for (std::size_t i = 0; i < job.size(); ++i) {
    const Plate& p = job[i];
    const std::string name = "plate " + std::to_string(i);
    if (p.side != 0 && p.side != 1)
      return name + ": side must be 0 or 1 (got " + std::to_string(p.side) + ")";
    if (!std::isfinite(p.y) || p.y < 0.0 || p.y > params.beam_length) {
      return name + ": y = " + metres(p.y) + " is outside the beam [0, " + metres(params.beam_length) + "]";
    }
    for (std::size_t j = 0; j < i; ++j) {
      const Plate& q = job[j];
      const double gap = std::abs(p.y - q.y);
      if (q.side == p.side && gap < params.min_plate_spacing - kTolerance) {
        return name + ": " + metres(gap) + " m from plate " + std::to_string(j) + " on side " +
               std::to_string(p.side) + " (minimum spacing " + metres(params.min_plate_spacing) + " m)";
      }
    }
  }
  return std::nullopt;
}

JobParseResult parse_jobs(const nlohmann::json& json, const CellParams& params) {
  JobParseResult result;
  if (json.is_array()) {
    if (json.empty()) {
      result.error = "the job array is empty";
      return result;
    }
    for (std::size_t i = 0; i < json.size(); ++i) {
      Job job;
      if (auto error = parse_one(json[i], params, "job " + std::to_string(i) + ": ", job)) {
        result.error = *error;
        result.jobs.clear();
        return result;
      }
      result.jobs.push_back(job);
    }
    return result;
  }
  Job job;
  if (auto error = parse_one(json, params, "", job)) {
    result.error = *error;
    return result;
  }
  result.jobs.push_back(job);
  return result;
}

JobParseResult parse_jobs_text(std::string_view text, const CellParams& params) {
  const nlohmann::json json = nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (json.is_discarded()) return JobParseResult{{}, "job is not valid JSON"};
  return parse_jobs(json, params);
}

JobParseResult load_job_file(const std::string& path, const CellParams& params) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return JobParseResult{{}, "cannot open job file '" + path + "'"};
  std::ostringstream text;
  text << in.rdbuf();
  JobParseResult result = parse_jobs_text(text.str(), params);
  if (!result.ok()) result.error = path + ": " + result.error;
  return result;
}

}  // namespace hbeam::sim
