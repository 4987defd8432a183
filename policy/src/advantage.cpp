#include "hbeam/policy/advantage.hpp"

namespace hbeam::policy {

void compute_gae(std::span<const float> rewards, std::span<const float> values,
                 std::span<const std::uint8_t> ends, std::span<const float> truncation_values,
                 std::span<const float> active, float bootstrap, float gamma, float lambda,
                 std::span<float> advantages, std::span<float> returns) noexcept {
  float next_value = bootstrap;  // Value at the agent's next decision (or after the last step).
  float reward_sum = 0.0f;       // Discounted rewards from this step up to that decision.
  float discount = 1.0f;         // gamma^k to that decision; 0 once an episode ends before it.
  float next_gae = 0.0f;
  for (std::size_t i = rewards.size(); i-- > 0;) {
    const auto end = static_cast<StepEnd>(ends[i]);
    if (end == StepEnd::kTerminal) {
      reward_sum = rewards[i];
      discount = 0.0f;
      next_gae = 0.0f;
    } else if (end == StepEnd::kTruncated) {
      // The cut state's value stands for the rest of the episode; the next episode does not leak back.
      reward_sum = rewards[i];
      discount = gamma;
      next_value = truncation_values[i];
      next_gae = 0.0f;
    } else {
      reward_sum = rewards[i] + gamma * reward_sum;
      discount *= gamma;
    }
    if (active[i] == 0.0f) {
      advantages[i] = 0.0f;
      returns[i] = values[i];
      continue;
    }
    const float delta = reward_sum + discount * next_value - values[i];
    const float gae = delta + lambda * discount * next_gae;
    advantages[i] = gae;
    returns[i] = gae + values[i];
    next_value = values[i];
    next_gae = gae;
    reward_sum = 0.0f;
    discount = 1.0f;
  }
}

}  // namespace hbeam::policy
