#pragma once
/// @file Which scheduler decides the cell: the one the configuration asks for (fixed, lowest-first,
/// planner or a learned model file), the planner as the fallback when it stalls or the lookahead
/// predicts it fails, and the lookahead workers that predict with the same kind of controller.
///
/// Lifecycle: configured (constructor: the model is loaded and validated; one that cannot be used
/// leaves the planner in charge, with the reason) -> primary <-> fallback (fall_back() during a job,
/// restore_primary() at its end). Use it from the control thread; the worker posts results there.

#include <boost/asio/any_io_executor.hpp>

#include <cstdint>
#include <memory>
#include <optional>
#include <string>

#include "hbeam/daemon/daemon_config.hpp"
#include "hbeam/daemon/lookahead_worker.hpp"
#include "hbeam/policy/model_file.hpp"
#include "hbeam/sim/controller.hpp"

namespace hbeam::daemon {

/// The cell's controller, its fallback and its lookahead.
class ControllerSelector {
 public:
  /// The scheduler a configuration names.
  enum class Kind { kFixed, kLowestFirst, kPlanner, kModel };

  /// The scheduler config.controller (or config.model) names; lookahead results go to on_result on ex.
  ControllerSelector(boost::asio::any_io_executor ex, const DaemonConfig& config, LookaheadWorker::Handler on_result);
  ~ControllerSelector();
  ControllerSelector(const ControllerSelector&) = delete;
  ControllerSelector& operator=(const ControllerSelector&) = delete;

  /// The controller deciding now.
  [[nodiscard]] sim::Controller& active() noexcept { return *active_; }
  /// Its name ("planner", "rmappo"...).
  [[nodiscard]] std::string name() const { return active_->name(); }
  /// True when the planner may still take over (the primary is not the planner and has not been replaced).
  [[nodiscard]] bool can_fall_back() const noexcept { return !on_fallback_ && primary_ != Kind::kPlanner; }
  /// True while the planner stands in for the primary.
  [[nodiscard]] bool on_fallback() const noexcept { return on_fallback_; }
  /// Why the planner decides instead of the configured scheduler (empty when it does not).
  [[nodiscard]] const std::string& fallback_reason() const noexcept { return fallback_reason_; }
  /// Times the planner took over.
  [[nodiscard]] std::uint64_t fallbacks() const noexcept { return fallbacks_; }
  /// Lookaheads submitted.
  [[nodiscard]] std::uint64_t lookaheads() const noexcept { return lookaheads_; }

  /// The planner takes over for the rest of the job (reset it before use); returns the name of the
  /// controller it replaces.
  std::string fall_back(const std::string& reason);
  /// The configured scheduler decides again (the next job).
  void restore_primary();
  /// Predicts the rest of job from state on the worker, with the controller deciding now (and, when
  /// at_start, with the planner too should that one fail); returns the request's tag.
  std::uint64_t submit_lookahead(const sim::Job& job, const sim::CellState& state, bool at_start);
  /// True when tag's answer still applies (asked for this job under the controller deciding now, and
  /// newer than any answer taken); marks it taken. On a slow PC a rollout can outlast the requests
  /// after it: its answer is older but still the only one there is.
  [[nodiscard]] bool take(std::uint64_t tag) noexcept;
  /// The newest request's tag (0 before any).
  [[nodiscard]] std::uint64_t last_tag() const noexcept { return tag_; }
  /// Joins the workers; no result is delivered after.
  void stop();

 private:
  [[nodiscard]] std::unique_ptr<sim::Controller> make(Kind kind) const;

  std::optional<policy::Model> model_;  // the learned model, when loadable
  Kind primary_ = Kind::kPlanner;
  std::unique_ptr<sim::Controller> active_;
  bool on_fallback_ = false;
  std::string fallback_reason_;
  std::unique_ptr<LookaheadWorker> start_lookahead_;  // the start predictions, at normal priority
  std::unique_ptr<LookaheadWorker> lookahead_;        // the running job's, in the background
  std::uint64_t tag_ = 0;
  std::uint64_t epoch_first_tag_ = 1;  // the first request under this job and controller
  std::uint64_t taken_tag_ = 0;        // the newest answer taken
  std::uint64_t fallbacks_ = 0;
  std::uint64_t lookaheads_ = 0;
};

}  // namespace hbeam::daemon
