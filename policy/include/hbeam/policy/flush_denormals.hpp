#pragma once
/// @file A scope in which the CPU flushes denormal floats to zero, for the decision path.

#if defined(__SSE__)
#include <xmmintrin.h>
#endif

namespace hbeam::policy {

/// Flushes denormal floats to zero (FTZ and DAZ) for its lifetime, then restores the thread's mode.
/// A GRU's hidden state decays towards zero, and once its values are denormal each operation on them
/// can cost a hundred cycles. Flushing them cut the p99 of a five-agent rMAPPO decision from 35-57 us
/// to 21-23 us (README, decision latency). The values flushed are below 1.2e-38, far under anything an action
/// depends on.
class FlushDenormals {
 public:
#if defined(__SSE__)
  /// Saves the thread's MXCSR and sets FTZ and DAZ.
  FlushDenormals() noexcept : saved_(_mm_getcsr()) { _mm_setcsr(saved_ | kFlushToZero | kDenormalsAreZero); }
  /// Restores the saved MXCSR.
  ~FlushDenormals() { _mm_setcsr(saved_); }
#else
  /// Nothing to do where SSE control is not available.
  FlushDenormals() noexcept = default;
#endif
  FlushDenormals(const FlushDenormals&) = delete;
  FlushDenormals& operator=(const FlushDenormals&) = delete;

 private:
#if defined(__SSE__)
  static constexpr unsigned kFlushToZero = 0x8000;
  static constexpr unsigned kDenormalsAreZero = 0x0040;
  unsigned saved_;
#endif
};

}  // namespace hbeam::policy
