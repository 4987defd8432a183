#pragma once
/// @file Thread priorities of hbeamd: the control loop (and the emulated stations, which stand in
/// for machines with controllers of their own) may run SCHED_FIFO, so that a busy PC does not delay
/// its steps; the workers beside it never do (a rollout under SCHED_FIFO would starve the rest).

#include <system_error>

namespace hbeam::daemon {

/// Highest SCHED_FIFO priority hbeamd accepts (the kernel's threaded interrupts run at 50).
inline constexpr int kMaxRealtimePriority = 49;

/// Runs the calling thread SCHED_FIFO at priority (1..kMaxRealtimePriority); an error (EPERM without
/// CAP_SYS_NICE or an RLIMIT_RTPRIO that allows it, EINVAL out of range) leaves it as it was.
[[nodiscard]] std::error_code enter_realtime(int priority) noexcept;

/// The calling thread leaves a real-time policy it inherited (SCHED_OTHER, nice unchanged); a
/// thread that has none is left alone. Always allowed.
void leave_realtime() noexcept;

/// The calling thread's SCHED_FIFO or SCHED_RR priority, 0 when it runs under another policy.
[[nodiscard]] int realtime_priority() noexcept;

}  // namespace hbeam::daemon
