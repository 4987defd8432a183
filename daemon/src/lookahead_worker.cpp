#include "hbeam/daemon/lookahead_worker.hpp"

#include "hbeam/daemon/realtime.hpp"

#include <sys/resource.h>
#include <unistd.h>

#include <boost/asio/post.hpp>

#include "hbeam/sim/cell_rules.hpp"
#include "hbeam/sim/environment.hpp"
#include "hbeam/sim/planner.hpp"

namespace hbeam::daemon {

Prediction predict_rest(const sim::CellParams& params, const sim::Job& job, const sim::CellState& state,
                        sim::Controller& controller) {
  sim::Environment env(params);
  env.restore(job, state);
  controller.reset(params, job, state);
  Prediction out;
  const int done_before = state.plates_done;
  const int pending_before = sim::pending_plates(job, state);
  // step() ends the episode by max_steps at the latest, so this loop is bounded.
  while (!env.done()) {
    sim::Actions a{};
    controller.decide(params, env.job(), env.state(), a);
    (void)sim::shield_actions(params, env.job(), env.state(), a);
    (void)env.step(a);
    if (out.next_event_step < 0 && (env.state().plates_done != done_before ||
                                    sim::pending_plates(job, env.state()) != pending_before))
      out.next_event_step = env.state().step;
  }
  const sim::EpisodeResult r = env.result();
  out.success = r.success;
  out.collision = r.collision;
  out.timeout = r.timeout;
  out.makespan_steps = r.makespan_steps;
  return out;
}

LookaheadWorker::LookaheadWorker(boost::asio::any_io_executor executor, const sim::CellParams& params,
                                 std::unique_ptr<sim::Controller> primary, Handler handler, Priority priority)
    : executor_(std::move(executor)),
      params_(params),
      handler_(std::move(handler)),
      primary_(std::move(primary)),
      planner_(std::make_unique<sim::Planner>()),
      priority_(priority),
      alive_(std::make_shared<std::atomic<bool>>(true)) {
  thread_ = std::thread([this] { run(); });
}

LookaheadWorker::~LookaheadWorker() {
  {
    std::lock_guard lock(mutex_);
    stop_ = true;
    *alive_ = false;
  }
  wake_.notify_all();
  thread_.join();
}

void LookaheadWorker::submit(LookaheadRequest request) {
  {
    std::lock_guard lock(mutex_);
    next_ = std::move(request);
  }
  wake_.notify_one();
}

std::uint64_t LookaheadWorker::completed() const noexcept {
  std::lock_guard lock(mutex_);
  return completed_;
}

void LookaheadWorker::run() {
  // A background rollout at nice 19 seldom preempts the control loop on its core and still runs on
  // an idle one; under a busy PC it may take many steps (its answer still counts when it comes). Not
  // being allowed to is no error: it runs as before.
  leave_realtime();  // started by a real-time control thread: a rollout must never starve it
  if (priority_ == Priority::kBackground) (void)setpriority(PRIO_PROCESS, static_cast<id_t>(gettid()), 19);
  for (;;) {
    LookaheadRequest request;
    {
      std::unique_lock lock(mutex_);
      wake_.wait(lock, [this] { return stop_ || next_.has_value(); });
      if (stop_) return;
      request = std::move(*next_);
      next_.reset();
    }
    LookaheadResult result;
    result.tag = request.tag;
    try {
      sim::Controller& first = request.primary && primary_ ? *primary_ : *planner_;
      result.first = predict_rest(params_, request.job, request.state, first);
      if (!result.first.success && request.planner_if_failed && &first != planner_.get())
        result.planner = predict_rest(params_, request.job, request.state, *planner_);
    } catch (const std::exception&) {
      result.first = Prediction{};  // a state the environment refuses predicts nothing good
    }
    std::shared_ptr<std::atomic<bool>> alive;
    {
      std::lock_guard lock(mutex_);
      ++completed_;
      alive = alive_;
    }
    boost::asio::post(executor_, [this, alive, result = std::move(result)] {
      if (*alive) handler_(result);
    });
  }
}

}  // namespace hbeam::daemon
