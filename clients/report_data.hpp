#pragma once
/// @file The pure pieces of hbeam-report: reading hbeam-train's logs by column name, the training
/// budget, smoothing and the percentages of the comparison. Kept apart from the program so that tests
/// can check them directly.

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace hbeam::report {

/// A log file that cannot be read as expected; what() names the file and what is wrong.
class LogError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// A numeric CSV file with a header line; empty fields read as NaN.
class CsvTable {
 public:
  /// Reads `path`; throws LogError on a missing file, a ragged row or a field that is not a number.
  [[nodiscard]] static CsvTable read(const std::filesystem::path& path);

  /// True when the header has `name`.
  [[nodiscard]] bool has(const std::string& name) const noexcept;
  /// The column called `name`; throws LogError naming the file and the column when there is none.
  [[nodiscard]] const std::vector<double>& column(const std::string& name) const;
  /// Number of data rows.
  [[nodiscard]] std::size_t rows() const noexcept { return rows_; }
  /// The file it came from.
  [[nodiscard]] const std::filesystem::path& path() const noexcept { return path_; }

 private:
  std::filesystem::path path_;
  std::vector<std::string> names_;
  std::vector<std::vector<double>> columns_;
  std::size_t rows_ = 0;
};

/// One row of a `<model>.groups.csv`: the episodes of one plate count that ended in one iteration.
struct GroupPoint {
  double env_steps = 0.0;    ///< Environment steps at the end of the iteration.
  std::size_t plates = 0;    ///< Plate count.
  double episodes = 0.0;     ///< Episodes of this plate count that ended in the iteration.
  double reward = 0.0;       ///< Their mean team return.
};

/// A point of the validation curve: makespan over LB of the mean policy on the validation jobs.
struct ValidationPoint {
  double env_steps = 0.0;  ///< Environment steps when validated.
  double over_lb = 0.0;    ///< eval_makespan_over_lb.
};

/// What one learner's training logs say: its budget and its curves.
struct TrainingLog {
  std::filesystem::path csv_path;     ///< `<model>.csv`.
  std::filesystem::path groups_path;  ///< `<model>.groups.csv`.
  std::filesystem::path json_path;    ///< `<model>.json`.
  bool has_csv = false;               ///< The iteration log exists.
  bool has_json = false;              ///< The run summary exists.
  std::optional<std::int64_t> env_steps;   ///< Environment steps trained.
  std::optional<std::int64_t> iterations;  ///< Iterations trained.
  std::optional<std::int64_t> imitation_iterations;  ///< Iterations flagged `imitation` in the log.
  std::optional<std::uint64_t> seed;       ///< Training seed (summary only).
  std::optional<std::int64_t> threads;     ///< Training threads (summary only).
  std::optional<double> wall_seconds;      ///< Wall time, from the summary or estimated from the log.
  bool wall_estimated = false;             ///< wall_seconds is the log's estimate.
  std::optional<std::string> algo;         ///< The summary's "algo".
  std::optional<std::string> plates;       ///< Plate counts trained on, "A-B" (summary only).
  std::optional<bool> finished;            ///< The summary's "finished": false while a run goes on.
  std::optional<std::string> command;      ///< The training command line (summary only).
  std::vector<GroupPoint> groups;          ///< The groups log, in file order.
  std::vector<ValidationPoint> validation; ///< Rows with a validation result.
};

/// Reads the logs beside a model file: `<model>.csv`, `<model>.groups.csv` and `<model>.json`, each
/// when it exists. Throws LogError for a file that exists but is malformed or lacks a needed column.
[[nodiscard]] TrainingLog read_training_log(const std::filesystem::path& model_path);

/// Wall time of a run estimated from its log: sum over rows of the steps of that row divided by its
/// steps per second. Rows without a positive rate count nothing.
[[nodiscard]] double estimated_wall_seconds(const std::vector<double>& env_steps,
                                            const std::vector<double>& steps_per_second);

/// Mean of the last `window` values up to each index, weighted (a zero total weight gives NaN).
[[nodiscard]] std::vector<double> moving_average(const std::vector<double>& values,
                                                 const std::vector<double>& weights, std::size_t window);

/// How much shorter `value` is than `reference`, in percent of `reference` (positive: shorter).
[[nodiscard]] double reduction_percent(double reference, double value) noexcept;

/// A command line as one string a POSIX shell reads back into the same words.
[[nodiscard]] std::string shell_join(const std::vector<std::string>& words);

/// One word quoted for a POSIX shell, left bare when it needs no quoting.
[[nodiscard]] std::string shell_quote(const std::string& word);

/// A model given as NAME=PATH.
struct ModelSpec {
  std::string name;               ///< Short name (letters, digits, '-', '_'): file names and keys.
  std::filesystem::path path;     ///< Model file.
};

/// Parses `--model NAME=PATH`; throws cli::ArgError naming the flag and the value.
[[nodiscard]] ModelSpec parse_model_spec(const std::string& text);

/// The paper's spelling of a learner's short name (rmappo -> rMAPPO); other names are kept.
[[nodiscard]] std::string display_name(const std::string& name);

}  // namespace hbeam::report
