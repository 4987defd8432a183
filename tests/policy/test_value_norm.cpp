#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "grad_check.hpp"
#include "hbeam/policy/value_norm.hpp"

namespace hbeam::policy {
namespace {

using test::randn;

// Closed form of K decayed updates: mean = sum_k w^(K-k) (1-w) m_k / (1 - w^K), likewise for
// the mean of squares; computed directly from the batches, not by the recursion.
struct Direct {
  double mean;
  double var;
};
Direct direct(const std::vector<std::vector<double>>& batches, double beta, bool per_element) {
  const std::size_t k_count = batches.size();
  double num = 0.0;
  double num_sq = 0.0;
  double debias = 0.0;
  for (std::size_t k = 0; k < k_count; ++k) {
    const auto& b = batches[k];
    double m = 0.0;
    double m2 = 0.0;
    for (const double x : b) {
      m += x / static_cast<double>(b.size());
      m2 += x * x / static_cast<double>(b.size());
    }
    // Weight of batch k: (1 - w_k) times the product of the later batches' w.
    double w_k = per_element ? std::pow(beta, static_cast<double>(b.size())) : beta;
    double later = 1.0;
    for (std::size_t j = k + 1; j < k_count; ++j) {
      later *= per_element ? std::pow(beta, static_cast<double>(batches[j].size())) : beta;
    }
    num += later * (1.0 - w_k) * m;
    num_sq += later * (1.0 - w_k) * m2;
    debias += later * (1.0 - w_k);
  }
  const double mean = num / debias;
  return {mean, std::max(num_sq / debias - mean * mean, 1e-2)};
}

Mat<double> row(const std::vector<double>& v) {
  Mat<double> m(1, static_cast<Index>(v.size()));
  for (std::size_t i = 0; i < v.size(); ++i) m(0, static_cast<Index>(i)) = v[i];
  return m;
}

TEST(ValueNorm, FirstUpdateGivesTheBatchStatistics) {
  ValueNorm vn;  // beta = 0.99999: debiasing removes the decay bias entirely
  vn.update<double>(row({1.0, 2.0, 3.0, 6.0}));
  EXPECT_NEAR(vn.mean()(0), 3.0, 1e-10);
  EXPECT_NEAR(vn.var()(0), (4.0 + 1.0 + 0.0 + 9.0) / 4.0, 1e-9);  // population variance 3.5
  const Mat<double> z = vn.normalize<double>(row({3.0, 3.0 + std::sqrt(3.5)}));
  EXPECT_NEAR(z(0, 0), 0.0, 1e-9);
  EXPECT_NEAR(z(0, 1), 1.0, 1e-9);
}

TEST(ValueNorm, SeveralUpdatesMatchTheClosedForm) {
  for (const bool per_element : {false, true}) {
    ValueNormConfig cfg;
    cfg.beta = 0.9;
    cfg.per_element_update = per_element;
    ValueNorm vn(cfg);
    const std::vector<std::vector<double>> batches{{1.0, 2.0, 4.0}, {10.0, -3.0}, {0.5, 0.5, 7.0, 2.0}};
    for (const auto& b : batches) vn.update<double>(row(b));
    const Direct d = direct(batches, 0.9, per_element);
    EXPECT_NEAR(vn.mean()(0), d.mean, 1e-12) << "per_element=" << per_element;
    EXPECT_NEAR(vn.var()(0), d.var, 1e-12) << "per_element=" << per_element;
  }
}

TEST(ValueNorm, DefaultBetaMatchesTheClosedFormToo) {
  ValueNorm vn;
  const std::vector<std::vector<double>> batches{{5.0, 7.0}, {-1.0, 0.0, 1.0}, {100.0}};
  for (const auto& b : batches) vn.update<double>(row(b));
  const Direct d = direct(batches, 0.99999, false);
  EXPECT_NEAR(vn.mean()(0), d.mean, 1e-8);
  EXPECT_NEAR(vn.var()(0), d.var, 1e-6);
}

TEST(ValueNorm, MaskedEntriesAreSkipped) {
  ValueNormConfig cfg;
  cfg.beta = 0.9;
  ValueNorm masked(cfg);
  ValueNorm plain(cfg);
  Mat<double> m(1, 4);
  m << 1, 0, 1, 0;
  masked.update<double>(row({2.0, 1000.0, 4.0, -1000.0}), &m);
  plain.update<double>(row({2.0, 4.0}));
  EXPECT_DOUBLE_EQ(masked.mean()(0), plain.mean()(0));
  EXPECT_DOUBLE_EQ(masked.var()(0), plain.var()(0));
  // A batch with no active entry leaves the statistics unchanged.
  const Mat<double> none = Mat<double>::Zero(1, 2);
  const double before = masked.mean()(0);
  masked.update<double>(row({50.0, 60.0}), &none);
  EXPECT_EQ(masked.mean()(0), before);
}

TEST(ValueNorm, PerRowStatisticsWithAnEmptyRow) {
  ValueNormConfig cfg;
  cfg.dim = 2;
  cfg.beta = 0.5;
  ValueNorm vn(cfg);
  Mat<double> x(2, 2);
  x << 1.0, 3.0,  //
      10.0, 20.0;
  vn.update<double>(x);
  Mat<double> mask(2, 2);
  mask << 1, 1,  //
      0, 0;
  Mat<double> y(2, 2);
  y << 5.0, 7.0,  //
      99.0, 99.0;
  vn.update<double>(y, &mask);
  // Row 0: (0.5*0.5*2 + 0.5*6) / (1 - 0.25) = 3.5 / 0.75; row 1 untouched: 15.
  EXPECT_NEAR(vn.mean()(0), 3.5 / 0.75, 1e-14);
  EXPECT_NEAR(vn.mean()(1), 15.0, 1e-14);
  EXPECT_NEAR(vn.var()(1), 25.0, 1e-12);
}

TEST(ValueNorm, VarianceFloorAndRoundTrip) {
  ValueNorm vn;
  vn.update<double>(row({4.0, 4.0, 4.0}));
  EXPECT_NEAR(vn.mean()(0), 4.0, 1e-10);
  EXPECT_EQ(vn.var()(0), ValueNorm::kMinVar);
  Rng rng(1);
  ValueNorm vn2;
  vn2.update<double>(Mat<double>(randn(1, 100, rng, 3.0).array() + 2.0));
  const Mat<double> y = randn(1, 10, rng);
  EXPECT_TRUE(vn2.normalize<double>(vn2.denormalize<double>(y)).isApprox(y, 1e-12));
  const Mat<double> dn = vn2.denormalize<double>(y);
  EXPECT_NEAR(dn(0, 3), y(0, 3) * std::sqrt(vn2.var()(0)) + vn2.mean()(0), 1e-12);
}

TEST(ValueNorm, StateRoundTripAndValidation) {
  ValueNormConfig cfg;
  cfg.beta = 0.8;
  ValueNorm vn(cfg);
  vn.update<double>(row({1.0, 5.0}));
  const ValueNorm copy(vn.state());
  EXPECT_EQ(copy.mean(), vn.mean());
  ValueNormState bad = vn.state();
  bad.debiasing_term(0) = -1.0;
  EXPECT_THROW(ValueNorm{bad}, std::invalid_argument);
  cfg.beta = 1.0;
  EXPECT_THROW(ValueNorm{cfg}, std::invalid_argument);
}

}  // namespace
}  // namespace hbeam::policy
