#pragma once
/// @file The reward check of issue #15: along the lowest-first rule's trajectory on seeded jobs, no
/// stall (G parked at a plate, G home, the serving welder off, ...) may earn a higher discounted team
/// return than the rule from the same state. `hbeam-train --check-reward` runs it.

#include <cstddef>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "hbeam/sim/cell_params.hpp"
#include "hbeam/sim/cell_state.hpp"
#include "hbeam/sim/environment.hpp"
#include "hbeam/sim/job.hpp"

namespace hbeam::sim {

/// A team reward to audit in place of the environment's: the step from `before` to `after`, whose
/// StepResult the environment returned. For fast-forwarding it must depend on the states, not the step.
using TeamRewardFn = std::function<double(const CellParams& params, const Job& job, const CellState& before,
                                          const CellState& after, const StepResult& step)>;

/// What to check.
struct RewardCheckOptions {
  std::size_t jobs = 200;          ///< Seeded jobs, plate counts cycling over min_plates..max_plates.
  std::size_t min_plates = 1;      ///< Fewest plates per job.
  std::size_t max_plates = 16;     ///< Most plates per job.
  std::uint64_t seed = 15;         ///< Job j has seed derive_seed(seed, plates, j / plate counts).
  std::optional<double> discount;  ///< Discount of the compared returns; default params.reward.gamma.
  int stride = 10;           ///< Also every stride-th step of the rule's trajectory (0: only the events).
  double tolerance = 1e-9;   ///< A variant must beat the rule by more than this (times max(1, |return|)).
  bool fast_forward = true;  ///< Sum a variant's unchanging state to the step limit in closed form.
  std::size_t max_violations = 50;  ///< Violations kept in the result (all are counted).
  unsigned threads = 1;             ///< Workers over the jobs; the result does not depend on it.
  TeamRewardFn reward;              ///< Empty: the environment's StepResult::team_reward.
};

/// One variant that beat the rule.
struct RewardViolation {
  std::uint64_t job_seed = 0;   ///< The job is generate_job(plates, job_seed, params).
  std::size_t plates = 0;       ///< Plates in the job.
  int step = 0;                 ///< The decision point: steps the rule had taken.
  std::string variant;          ///< Name of the variant.
  double rule_return = 0.0;     ///< The rule's discounted team return from there.
  double variant_return = 0.0;  ///< The variant's.
};

/// The check's outcome.
struct RewardCheckResult {
  std::size_t jobs = 0;             ///< Jobs played.
  std::size_t rule_failures = 0;    ///< Jobs the rule itself did not finish.
  std::size_t decision_points = 0;  ///< States compared from.
  std::size_t comparisons = 0;      ///< Variant runs compared with the rule.
  std::size_t violation_count = 0;  ///< Comparisons a variant won.
  std::size_t ties = 0;             ///< Comparisons within the tolerance (the variant did the rule's work).
  std::vector<RewardViolation> violations;  ///< The first max_violations of them, in job order.
  double worst_margin = 0.0;                ///< Least rule - variant return over all comparisons.
  RewardViolation worst;                    ///< The comparison with that margin.
  double least_untied_margin = 0.0;         ///< Least rule - variant return among the comparisons not tied.
  RewardViolation least_untied;             ///< The comparison with that margin.
  /// True when no variant beat the rule anywhere.
  [[nodiscard]] bool ok() const noexcept { return violation_count == 0; }
};

/// The stall variants' names, in the order they are played.
[[nodiscard]] std::vector<std::string> reward_check_variants();

/// Plays the rule on each job, and every variant from each decision point (the start, every step at
/// which G starts carrying or a plate is finished, and every stride-th step) to the episode's end.
/// Throws ConfigError on bad options.
[[nodiscard]] RewardCheckResult check_reward(const CellParams& params,
                                             const RewardCheckOptions& options = {});

/// One line naming a violation (or the worst comparison).
[[nodiscard]] std::string format_violation(const RewardViolation& v);

}  // namespace hbeam::sim
