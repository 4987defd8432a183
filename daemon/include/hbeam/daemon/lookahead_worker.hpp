#pragma once
/// @file The lookahead off the control thread: a worker that rolls the rest of a job out in sim's
/// Environment with the cell's controller (or the planner) and posts the prediction back. Both
/// controllers are built once and reset for each rollout.

#include <boost/asio/any_io_executor.hpp>

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <thread>

#include "hbeam/sim/cell_params.hpp"
#include "hbeam/sim/cell_state.hpp"
#include "hbeam/sim/controller.hpp"
#include "hbeam/sim/job.hpp"

namespace hbeam::daemon {

/// A prediction of the rest of a job from a state, made in the embedded environment.
struct Prediction {
  bool success = false;    ///< the job finishes without collision or timeout
  bool collision = false;  ///< a collision was predicted
  bool timeout = false;    ///< the step limit was predicted to pass
  int makespan_steps = 0;  ///< predicted makespan (absolute plan steps)
  int next_event_step = -1;  ///< the plan step of the next plate start or done, or -1
};

/// Rolls controller out from state to the job's end (bounded by max_steps); resets controller first.
[[nodiscard]] Prediction predict_rest(const sim::CellParams& params, const sim::Job& job, const sim::CellState& state,
                                      sim::Controller& controller);

/// What to predict.
struct LookaheadRequest {
  std::uint64_t tag = 0;        ///< returned with the answer (the job and request it belongs to)
  sim::Job job;                 ///< the job
  sim::CellState state;         ///< from this state
  bool primary = false;            ///< with the cell's own controller (else the planner)
  bool planner_if_failed = false;  ///< also with the planner when the primary one fails
};

/// The answer.
struct LookaheadResult {
  std::uint64_t tag = 0;                  ///< the request's tag
  Prediction first;                       ///< with the controller asked for
  std::optional<Prediction> planner;      ///< with the planner, when asked for and the first failed
};

/// One worker thread; the newest request replaces one not yet started. Results go to the handler on
/// the executor given (the control thread). Destroying it joins the thread.
class LookaheadWorker {
 public:
  /// Receives results on the executor.
  using Handler = std::function<void(const LookaheadResult&)>;
  /// How the worker's thread competes for the CPU.
  enum class Priority {
    kNormal,      ///< a job waits for the answer (the start prediction): as urgent as the loop
    kBackground,  ///< the cell runs meanwhile: nice 19, seldom preempting the control loop
  };
  /// A worker for params predicting with its own instance of the cell's controller (primary).
  LookaheadWorker(boost::asio::any_io_executor executor, const sim::CellParams& params,
                  std::unique_ptr<sim::Controller> primary, Handler handler, Priority priority);
  ~LookaheadWorker();
  LookaheadWorker(const LookaheadWorker&) = delete;
  LookaheadWorker& operator=(const LookaheadWorker&) = delete;

  /// Queues a request (replacing one still waiting).
  void submit(LookaheadRequest request);
  /// Requests answered.
  [[nodiscard]] std::uint64_t completed() const noexcept;

 private:
  void run();

  boost::asio::any_io_executor executor_;
  sim::CellParams params_;
  Handler handler_;
  std::unique_ptr<sim::Controller> primary_;
  std::unique_ptr<sim::Controller> planner_;
  mutable std::mutex mutex_;
  std::condition_variable wake_;
  std::optional<LookaheadRequest> next_;
  bool stop_ = false;
  std::uint64_t completed_ = 0;
  Priority priority_;
  std::shared_ptr<std::atomic<bool>> alive_;  // results posted after destruction are dropped
  std::thread thread_;
};

}  // namespace hbeam::daemon
