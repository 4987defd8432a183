#pragma once

// Central finite differences for gradient tests (double precision).

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <span>
#include <string>
#include <vector>

#include "hbeam/policy/rng.hpp"
#include "hbeam/policy/types.hpp"

namespace hbeam::policy::test {

/// d f / d x_i by central differences; x is perturbed in place and restored.
template <typename F>
std::vector<double> numeric_gradient(std::span<double> x, F&& f, double h = 1e-6) {
  std::vector<double> g(x.size());
  for (std::size_t i = 0; i < x.size(); ++i) {
    const double saved = x[i];
    x[i] = saved + h;
    const double fp = f();
    x[i] = saved - h;
    const double fm = f();
    x[i] = saved;
    g[i] = (fp - fm) / (2.0 * h);
  }
  return g;
}

/// Expects analytic and numeric gradients to agree: relative error of the whole vector below
/// `tol`, and every element within tol * (|numeric| + 1e-3) -- FD noise is ~1e-10 absolute.
inline void expect_gradients_close(std::span<const double> analytic, std::span<const double> numeric,
                                   const std::string& what, double tol = 1e-5) {
  ASSERT_EQ(analytic.size(), numeric.size()) << what;
  double diff2 = 0.0;
  double norm2 = 0.0;
  double worst = 0.0;
  std::size_t worst_i = 0;
  for (std::size_t i = 0; i < analytic.size(); ++i) {
    const double d = analytic[i] - numeric[i];
    diff2 += d * d;
    norm2 += analytic[i] * analytic[i] + numeric[i] * numeric[i];
    const double rel = std::abs(d) / (std::abs(numeric[i]) + 1e-3);
    if (rel > worst) {
      worst = rel;
      worst_i = i;
    }
  }
  ASSERT_GT(norm2, 0.0) << what << ": gradient is identically zero, the test checks nothing";
  const double rel = std::sqrt(diff2 / norm2);
  EXPECT_LT(rel, tol) << what << ": relative error of the gradient vector";
  EXPECT_LT(worst, tol) << what << ": element " << worst_i << " analytic " << analytic[worst_i]
                        << " numeric " << numeric[worst_i];
}

/// Matrix of standard normal samples.
inline Mat<double> randn(Index rows, Index cols, Rng& rng, double scale = 1.0) {
  Mat<double> m(rows, cols);
  for (Index j = 0; j < cols; ++j) {
    for (Index i = 0; i < rows; ++i) m(i, j) = scale * rng.normal();
  }
  return m;
}

/// Views a matrix's storage as a span.
inline std::span<double> as_span(Mat<double>& m) {
  return {m.data(), static_cast<std::size_t>(m.size())};
}

/// Copies a matrix's storage into a vector.
inline std::vector<double> to_vector(const Mat<double>& m) {
  return {m.data(), m.data() + m.size()};
}

}  // namespace hbeam::policy::test
