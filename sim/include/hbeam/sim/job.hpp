#pragma once
/// @file A job: the stiffener plates to rivet and weld, and its JSON format.

#include <array>
#include <cstddef>
#include <nlohmann/json_fwd.hpp>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "hbeam/sim/cell_params.hpp"

namespace hbeam::sim {

/// One stiffener plate: the beam it goes on and its position along it.
struct Plate {
  int side = 0;    ///< 0 the left beam, 1 the right beam.
  double y = 0.0;  ///< Position along the beam in metres.
};

/// The plates of one job, in a fixed-capacity buffer so that a job copies without allocating.
class Job {
 public:
  Job() = default;
  /// A job of the given plates; throws std::length_error past kMaxPlates.
  explicit Job(std::span<const Plate> plates);

  /// Appends a plate; throws std::length_error past kMaxPlates.
  void push_back(const Plate& plate);
  /// Number of plates.
  [[nodiscard]] std::size_t size() const noexcept { return count_; }
  /// True when the job has no plates.
  [[nodiscard]] bool empty() const noexcept { return count_ == 0; }
  /// Plate i (unchecked).
  [[nodiscard]] const Plate& operator[](std::size_t i) const noexcept { return plates_[i]; }
  /// The plates as a span.
  [[nodiscard]] std::span<const Plate> plates() const noexcept { return {plates_.data(), count_}; }
  /// The job in the spec's JSON format.
  [[nodiscard]] nlohmann::json to_json() const;

 private:
  std::array<Plate, kMaxPlates> plates_{};
  std::size_t count_ = 0;
};

/// Outcome of parsing or checking jobs: the jobs, or a message naming what is wrong.
struct JobParseResult {
  std::vector<Job> jobs;  ///< Parsed jobs (empty on error).
  std::string error;      ///< Empty on success.
  /// True when parsing succeeded.
  [[nodiscard]] bool ok() const noexcept { return error.empty(); }
};

/// Checks a job against the cell's rules; returns a message naming the plate, or nullopt when valid.
[[nodiscard]] std::optional<std::string> check_job(const Job& job, const CellParams& params);

/// Parses one job object {"plates": [...]} or an array of them, and checks each.
[[nodiscard]] JobParseResult parse_jobs(const nlohmann::json& json, const CellParams& params);

/// Parses JSON text (a job or an array of jobs); malformed JSON is an error, never an exception.
[[nodiscard]] JobParseResult parse_jobs_text(std::string_view text, const CellParams& params);

/// Reads a job file; a missing file, malformed JSON or a bad plate is an error naming it.
[[nodiscard]] JobParseResult load_job_file(const std::string& path, const CellParams& params);

}  // namespace hbeam::sim
