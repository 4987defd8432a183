#pragma once
/// @file Generalised advantage estimation over one agent's own decisions.

#include <cstdint>
#include <span>

namespace hbeam::policy {

/// GAE for one agent over T consecutive steps of one environment. The steps where the agent is
/// masked (active 0, the environment drives it) belong to the transition from its previous
/// decision to its next: their rewards are summed into it, discounted, and its value is never read
/// there, so a value head trained only on active steps gives unbiased targets. On masked steps the
/// advantage is 0 and the return is the value. done[t] != 0 ends the episode after step t's reward;
/// `bootstrap` is the value of the state after the last step. Spans must all have T entries.
void compute_gae(std::span<const float> rewards, std::span<const float> values,
                 std::span<const std::uint8_t> done, std::span<const float> active, float bootstrap,
                 float gamma, float lambda, std::span<float> advantages, std::span<float> returns) noexcept;

}  // namespace hbeam::policy
