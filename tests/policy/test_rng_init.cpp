#include <gtest/gtest.h>

#include <cmath>

#include "hbeam/policy/init.hpp"
#include "hbeam/policy/networks.hpp"
#include "hbeam/policy/rng.hpp"

namespace hbeam::policy {
namespace {

TEST(SplitMix64, MatchesReferenceOutputForSeedZero) {
  SplitMix64 sm(0);
  EXPECT_EQ(sm.next(), 0xE220A8397B1DCDAFULL);
  EXPECT_EQ(sm.next(), 0x6E789E6AA1B965F4ULL);
  EXPECT_EQ(sm.next(), 0x06C45D188009454FULL);
}

TEST(Xoshiro256StarStar, MatchesHandComputedOutputs) {
  // State {1,2,3,4}: out0 = rotl(2*5, 7)*9 = 11520; after one step s1 = 0 so out1 = 0;
  // then s1 = 262149 and out2 = 262149*5*128*9.
  Rng rng = Rng::from_state({1, 2, 3, 4});
  EXPECT_EQ(rng.next_u64(), 11520U);
  EXPECT_EQ(rng.next_u64(), 0U);
  EXPECT_EQ(rng.next_u64(), 1509978240U);
}

TEST(Rng, SameSeedSameStreamAndUniformInRange) {
  Rng a(42);
  Rng b(42);
  Rng c(43);
  bool differs = false;
  for (int i = 0; i < 1000; ++i) {
    const double u = a.uniform();
    EXPECT_EQ(u, b.uniform());
    EXPECT_GE(u, 0.0);
    EXPECT_LT(u, 1.0);
    differs = differs || u != c.uniform();
  }
  EXPECT_TRUE(differs);
}

TEST(Rng, NormalHasUnitMoments) {
  Rng rng(7);
  constexpr int kN = 200000;
  double sum = 0.0;
  double sum2 = 0.0;
  double sum4 = 0.0;
  for (int i = 0; i < kN; ++i) {
    const double z = rng.normal();
    sum += z;
    sum2 += z * z;
    sum4 += z * z * z * z;
  }
  // Standard errors: mean 1/sqrt(N) = 0.0022, var sqrt(2/N) = 0.0032, 4th moment ~0.024.
  EXPECT_NEAR(sum / kN, 0.0, 0.012);
  EXPECT_NEAR(sum2 / kN, 1.0, 0.016);
  EXPECT_NEAR(sum4 / kN, 3.0, 0.12);
}

TEST(OrthogonalInit, TallAndWideMatricesAreOrthogonalTimesGain) {
  Rng rng(1);
  const Mat<double> tall = orthogonal_matrix(8, 3, 2.0, rng);  // orthonormal columns * 2
  EXPECT_TRUE((tall.transpose() * tall).isApprox(4.0 * Mat<double>::Identity(3, 3), 1e-12));
  const Mat<double> wide = orthogonal_matrix(3, 8, 0.5, rng);  // orthonormal rows * 0.5
  EXPECT_TRUE((wide * wide.transpose()).isApprox(0.25 * Mat<double>::Identity(3, 3), 1e-12));
  const Mat<double> square = orthogonal_matrix(5, 5, 1.0, rng);
  EXPECT_TRUE((square * square.transpose()).isApprox(Mat<double>::Identity(5, 5), 1e-12));
}

TEST(OrthogonalInit, SignConventionMakesRDiagonalPositive) {
  // torch multiplies Q by sign(diag(R)), so Q^T A has a positive diagonal for the drawn A.
  Rng draw(5);
  Mat<double> a(6, 4);
  for (Index i = 0; i < 6; ++i) {
    for (Index j = 0; j < 4; ++j) a(i, j) = draw.normal();
  }
  Rng rng(5);
  const Mat<double> q = orthogonal_matrix(6, 4, 1.0, rng);
  const Mat<double> r = q.transpose() * a;
  for (Index j = 0; j < 4; ++j) EXPECT_GT(r(j, j), 0.0);
  EXPECT_NEAR(r(1, 0), 0.0, 1e-12);  // upper triangular
}

TEST(NetworkInit, MappoGainsAndDeterminism) {
  ActorConfig cfg;
  cfg.trunk.input_dim = 10;
  cfg.action_dim = 3;
  Actor<double> a(cfg, 11);
  Actor<double> b(cfg, 11);
  Actor<float> f(cfg, 11);
  ASSERT_EQ(a.parameters().size(), b.parameters().size());
  for (std::size_t i = 0; i < a.parameters().size(); ++i) {
    ASSERT_EQ(a.parameters()[i], b.parameters()[i]);
    ASSERT_EQ(f.parameters()[i], static_cast<float>(a.parameters()[i]));
  }
  // First layer 64 x 10 (tall): W^T W = 2 I (ReLU gain sqrt 2).
  const ConstMatMap<double> w0(a.parameters().data(), 64, 10);
  EXPECT_TRUE((w0.transpose() * w0).isApprox(2.0 * Mat<double>::Identity(10, 10), 1e-12));
  // Action mean 3 x 64 (wide): W W^T = 1e-4 I (gain 0.01); log std starts at log_std_init.
  const auto& head = a.head().mean_layer();
  const Mat<double> wh = head.weight();
  EXPECT_TRUE((wh * wh.transpose()).isApprox(1e-4 * Mat<double>::Identity(3, 3), 1e-10));
  EXPECT_EQ(a.head().raw_log_std().norm(), 0.0);
  EXPECT_EQ(head.bias().norm(), 0.0);
  // Value head 2 x 64: gain 1.
  CriticConfig ccfg;
  ccfg.trunk.input_dim = 12;
  ccfg.value_count = 2;
  Critic<double> critic(ccfg, 3);
  const auto p = critic.parameters();
  const ConstMatMap<double> wv(p.data() + p.size() - 2 - 2 * 64, 2, 64);
  EXPECT_TRUE((wv * wv.transpose()).isApprox(Mat<double>::Identity(2, 2), 1e-12));
}

}  // namespace
}  // namespace hbeam::policy
