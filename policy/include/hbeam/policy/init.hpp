#pragma once

// Orthogonal weight initialisation, as torch.nn.init.orthogonal_: QR of a Gaussian matrix,
// signs fixed by diag(R), scaled by a gain. Computed in double and cast, so float and double
// networks built from the same seed hold the same (rounded) weights.

#include "hbeam/policy/rng.hpp"
#include "hbeam/policy/types.hpp"

namespace hbeam::policy {

/// Gain for layers followed by ReLU (torch.nn.init.calculate_gain("relu")).
inline constexpr double kReluGain = 1.4142135623730951;
/// Gain for layers followed by tanh (torch.nn.init.calculate_gain("tanh")).
inline constexpr double kTanhGain = 5.0 / 3.0;
/// Gain of the Gaussian head's mean layer (small, so initial actions are near zero).
inline constexpr double kActionMeanGain = 0.01;
/// Gain of the value head.
inline constexpr double kValueGain = 1.0;

/// Orthogonal rows x cols matrix times `gain` (orthonormal columns if rows >= cols, else rows).
[[nodiscard]] Mat<double> orthogonal_matrix(Index rows, Index cols, double gain, Rng& rng);

/// Fills `w` with orthogonal_matrix(w.rows(), w.cols(), gain, rng) cast to T.
template <typename T>
void orthogonal_fill(MatMap<T> w, double gain, Rng& rng) {
  w = orthogonal_matrix(w.rows(), w.cols(), gain, rng).template cast<T>();
}

}  // namespace hbeam::policy
