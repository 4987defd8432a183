#pragma once
/// @file Generalised advantage estimation over one agent's own decisions.

#include <cstdint>
#include <span>

namespace hbeam::policy {

/// How a step ends: the episode goes on, ends for good, or is cut by a time limit.
enum class StepEnd : std::uint8_t {
  kNone = 0,       ///< The episode goes on after the step.
  kTerminal = 1,   ///< The episode ended after the step's reward: nothing follows.
  kTruncated = 2,  ///< A time limit cut the episode after the step: its future is bootstrapped.
};

/// GAE for one agent over T consecutive steps of one environment. The steps where the agent is
/// masked (active 0, the environment drives it) belong to the transition from its previous
/// decision to its next: their rewards are summed into it, discounted, and its value is never read
/// there, so a value head trained only on active steps gives unbiased targets. On masked steps the
/// advantage is 0 and the return is the value. ends[t] (a StepEnd) says whether the episode ended
/// after step t's reward: kTerminal adds nothing after it, kTruncated adds gamma times
/// truncation_values[t], the value of the state the time limit cut (read only there); either way
/// nothing of the next episode leaks back. `bootstrap` is the value of the state after the last step.
/// Spans must all have T entries.
void compute_gae(std::span<const float> rewards, std::span<const float> values,
                 std::span<const std::uint8_t> ends, std::span<const float> truncation_values,
                 std::span<const float> active, float bootstrap, float gamma, float lambda,
                 std::span<float> advantages, std::span<float> returns) noexcept;

}  // namespace hbeam::policy
