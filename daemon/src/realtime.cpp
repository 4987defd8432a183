#include "hbeam/daemon/realtime.hpp"

#include <pthread.h>
#include <sched.h>

namespace hbeam::daemon {

std::error_code enter_realtime(int priority) noexcept {
  if (priority < 1 || priority > kMaxRealtimePriority) return std::make_error_code(std::errc::invalid_argument);
  sched_param param{};
  param.sched_priority = priority;
  if (const int rc = pthread_setschedparam(pthread_self(), SCHED_FIFO, &param); rc != 0)
    return {rc, std::generic_category()};
  return {};
}

void leave_realtime() noexcept {
  int policy = SCHED_OTHER;
  sched_param param{};
  if (pthread_getschedparam(pthread_self(), &policy, &param) != 0) return;
  if (policy != SCHED_FIFO && policy != SCHED_RR) return;
  param.sched_priority = 0;
  (void)pthread_setschedparam(pthread_self(), SCHED_OTHER, &param);
}

int realtime_priority() noexcept {
  int policy = SCHED_OTHER;
  sched_param param{};
  if (pthread_getschedparam(pthread_self(), &policy, &param) != 0) return 0;
  return policy == SCHED_FIFO || policy == SCHED_RR ? param.sched_priority : 0;
}

}  // namespace hbeam::daemon
