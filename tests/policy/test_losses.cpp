#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <vector>

#include "grad_check.hpp"
#include "hbeam/policy/losses.hpp"

namespace hbeam::policy {
namespace {

using test::as_span;
using test::expect_gradients_close;
using test::numeric_gradient;
using test::randn;
using test::to_vector;

Vec<double> vec(std::initializer_list<double> v) {
  Vec<double> out(static_cast<Index>(v.size()));
  Index i = 0;
  for (const double x : v) out(i++) = x;
  return out;
}

// Five active samples worked out by hand (eps = 0.2), plus one masked sample with garbage:
//  #  log r  r        A   r A        clip(r) A   min       case
//  0   0.1   1.10517  2   2.21034    2.21034     2.21034   inside the clip range
//  1   0.3   1.34986  1   1.34986    1.2         1.2       clipped above, A > 0 -> no grad
//  2  -0.4   0.67032 -1  -0.67032   -0.8        -0.8       clipped below, A < 0 -> no grad
//  3   0.3   1.34986 -1  -1.34986   -1.2        -1.34986   r > 1+eps but A < 0: unclipped
//  4  -0.4   0.67032  2   1.34064    1.6         1.34064   r < 1-eps but A > 0: unclipped
// loss = -(2.21034 + 1.2 - 0.8 - 1.34986 + 1.34064) / 5 = -0.520224624...
TEST(PpoSurrogate, HandWorkedCaseCoversBothClipSides) {
  const Vec<double> old_lp = vec({-1.0, -2.0, 0.5, -0.3, 1.0, 0.0});
  const Vec<double> lp = old_lp + vec({0.1, 0.3, -0.4, 0.3, -0.4, 30.0});
  const Vec<double> adv = vec({2.0, 1.0, -1.0, -1.0, 2.0, 1e9});
  const Vec<double> mask = vec({1, 1, 1, 1, 1, 0});
  const auto s = ppo_surrogate<double>(lp, old_lp, adv, mask, 0.2);
  EXPECT_NEAR(s.loss, -0.5202246241293143, 1e-14);
  EXPECT_NEAR(s.d_log_prob(0), -std::exp(0.1) * 2.0 / 5.0, 1e-15);
  EXPECT_EQ(s.d_log_prob(1), 0.0);
  EXPECT_EQ(s.d_log_prob(2), 0.0);
  EXPECT_NEAR(s.d_log_prob(3), std::exp(0.3) / 5.0, 1e-15);
  EXPECT_NEAR(s.d_log_prob(4), -std::exp(-0.4) * 2.0 / 5.0, 1e-15);
  EXPECT_EQ(s.d_log_prob(5), 0.0);
  EXPECT_NEAR(s.clip_fraction, 0.8, 1e-15);
  EXPECT_NEAR(s.approx_kl, 0.04910572505978656, 1e-15);
}

TEST(PpoSurrogate, EqualPoliciesGiveMinusMeanAdvantage) {
  const Vec<double> lp = vec({-1.0, -2.0, -3.0});
  const Vec<double> adv = vec({1.0, 2.0, 6.0});
  const auto s = ppo_surrogate<double>(lp, lp, adv, Vec<double>::Ones(3), 0.2);
  EXPECT_DOUBLE_EQ(s.loss, -3.0);
  EXPECT_EQ(s.clip_fraction, 0.0);
  EXPECT_EQ(s.approx_kl, 0.0);
  EXPECT_DOUBLE_EQ(s.d_log_prob(2), -2.0);
}

TEST(PpoSurrogate, GradientMatchesFiniteDifferences) {
  Rng rng(1);
  Mat<double> lp = randn(20, 1, rng, 0.3);
  const Vec<double> old_lp = Vec<double>::Zero(20);
  const Vec<double> adv = randn(20, 1, rng);
  Vec<double> mask = Vec<double>::Ones(20);
  mask(4) = 0.0;
  mask(11) = 0.0;
  const auto loss = [&] {
    return ppo_surrogate<double>(Vec<double>(lp), old_lp, adv, mask, 0.2).loss;
  };
  const auto s = ppo_surrogate<double>(Vec<double>(lp), old_lp, adv, mask, 0.2);
  EXPECT_GT(s.clip_fraction, 0.0);
  expect_gradients_close(to_vector(s.d_log_prob), numeric_gradient(as_span(lp), loss), "PPO surrogate");
}

TEST(PpoActorLoss, CombinesSurrogateAndEntropyBonus) {
  const Vec<double> lp = vec({-1.0, -1.0, -1.0});
  const Vec<double> adv = vec({1.0, 2.0, 3.0});
  const Vec<double> ent = vec({1.5, 1.5, 99.0});
  const Vec<double> mask = vec({1, 1, 0});
  const auto l = ppo_actor_loss<double>(lp, lp, adv, ent, mask, 0.2, 0.01);
  EXPECT_DOUBLE_EQ(l.policy_loss, -1.5);
  EXPECT_DOUBLE_EQ(l.entropy, 1.5);
  EXPECT_DOUBLE_EQ(l.loss, -1.5 - 0.015);
  EXPECT_DOUBLE_EQ(l.d_entropy(0), -0.005);
  EXPECT_EQ(l.d_entropy(2), 0.0);
}

TEST(MaskedMean, AveragesActiveSamplesOnly) {
  const auto m = masked_mean<double>(vec({1.0, 100.0, 3.0}), vec({1, 0, 1}));
  EXPECT_DOUBLE_EQ(m.value, 2.0);
  EXPECT_DOUBLE_EQ(m.grad(0), 0.5);
  EXPECT_EQ(m.grad(1), 0.0);
  const auto none = masked_mean<double>(vec({1.0, 2.0}), vec({0, 0}));
  EXPECT_EQ(none.value, 0.0);
  EXPECT_EQ(none.grad.norm(), 0.0);
}

// v = [1.0, 0.6, 1.0, masked], v_old = [0.5, 0.5, 0.5, 0], R = [2.0, 2.0, 0.8, 1e6], eps 0.2:
//  #0 e = 1.0 (0.5); clipped v 0.7, e = 1.3 (0.845) -> max = clipped, |v-v_old| > eps -> grad 0
//  #1 |v-v_old| = 0.1 < eps: both e = 1.4 (0.98), grad -1.4/3
//  #2 e = -0.2 (0.02); clipped e = 0.1 (0.005) -> max = unclipped, grad +0.2/3
TEST(ValueLoss, HandWorkedClippedMse) {
  Mat<double> v(1, 4);
  v << 1.0, 0.6, 1.0, 5.0;
  Mat<double> v_old(1, 4);
  v_old << 0.5, 0.5, 0.5, 0.0;
  Mat<double> ret(1, 4);
  ret << 2.0, 2.0, 0.8, 1e6;
  Mat<double> mask(1, 4);
  mask << 1, 1, 1, 0;
  const auto l = value_loss<double>(v, v_old, ret, mask);
  EXPECT_NEAR(l.loss, (0.845 + 0.98 + 0.02) / 3.0, 1e-15);
  EXPECT_EQ(l.d_values(0, 0), 0.0);
  EXPECT_NEAR(l.d_values(0, 1), -1.4 / 3.0, 1e-15);
  EXPECT_NEAR(l.d_values(0, 2), 0.2 / 3.0, 1e-15);
  EXPECT_EQ(l.d_values(0, 3), 0.0);

  ValueLossConfig unclipped;
  unclipped.clipped = false;
  const auto u = value_loss<double>(v, v_old, ret, mask, unclipped);
  EXPECT_NEAR(u.loss, (0.5 + 0.98 + 0.02) / 3.0, 1e-15);
  EXPECT_NEAR(u.d_values(0, 0), -1.0 / 3.0, 1e-15);

  // Huber, delta 1: #0 max(0.5, 1.3 - 0.5) = 0.8 (clipped, grad 0); #1 1.4 - 0.5 = 0.9, grad
  // -1/3; #2 0.02, grad 0.2/3.
  ValueLossConfig hub;
  hub.huber = true;
  hub.huber_delta = 1.0;
  const auto h = value_loss<double>(v, v_old, ret, mask, hub);
  EXPECT_NEAR(h.loss, (0.8 + 0.9 + 0.02) / 3.0, 1e-15);
  EXPECT_EQ(h.d_values(0, 0), 0.0);
  EXPECT_NEAR(h.d_values(0, 1), -1.0 / 3.0, 1e-15);
  EXPECT_NEAR(h.d_values(0, 2), 0.2 / 3.0, 1e-15);
}

TEST(ValueLoss, HuberIsSymmetric) {
  EXPECT_DOUBLE_EQ(huber(0.5, 1.0), 0.125);
  EXPECT_DOUBLE_EQ(huber(3.0, 1.0), 2.5);
  EXPECT_DOUBLE_EQ(huber(-3.0, 1.0), 2.5);  // MAPPO's reference returns 0 here (e > d only)
}

TEST(ValueLoss, GradientsMatchFiniteDifferences) {
  Rng rng(2);
  Mat<double> v = randn(3, 8, rng);
  const Mat<double> v_old = v + randn(3, 8, rng, 0.4);
  const Mat<double> ret = randn(3, 8, rng, 2.0);
  Mat<double> mask = Mat<double>::Ones(3, 8);
  mask(0, 2) = 0.0;
  mask(2, 7) = 0.0;
  for (const bool clipped : {true, false}) {
    for (const bool hub : {false, true}) {
      ValueLossConfig cfg;
      cfg.clipped = clipped;
      cfg.huber = hub;
      cfg.huber_delta = 1.0;
      const auto loss = [&] { return value_loss<double>(v, v_old, ret, mask, cfg).loss; };
      const auto l = value_loss<double>(v, v_old, ret, mask, cfg);
      expect_gradients_close(to_vector(l.d_values), numeric_gradient(as_span(v), loss),
                             std::string("value loss clipped=") + (clipped ? "1" : "0") +
                                 " huber=" + (hub ? "1" : "0"));
    }
  }
}

TEST(Masking, MaskedSamplesDoNotEnterTheNormaliser) {
  // The masked mean of a batch equals the plain mean of the active sub-batch.
  Rng rng(3);
  const Vec<double> lp = randn(6, 1, rng, 0.3);
  const Vec<double> old_lp = randn(6, 1, rng, 0.3);
  const Vec<double> adv = randn(6, 1, rng);
  const Vec<double> mask = vec({1, 0, 1, 1, 0, 1});
  const std::vector<Index> active{0, 2, 3, 5};
  Vec<double> lp_a(4);
  Vec<double> old_a(4);
  Vec<double> adv_a(4);
  for (Index k = 0; k < 4; ++k) {
    lp_a(k) = lp(active[static_cast<std::size_t>(k)]);
    old_a(k) = old_lp(active[static_cast<std::size_t>(k)]);
    adv_a(k) = adv(active[static_cast<std::size_t>(k)]);
  }
  const auto full = ppo_surrogate<double>(lp, old_lp, adv, mask, 0.2);
  const auto sub = ppo_surrogate<double>(lp_a, old_a, adv_a, Vec<double>::Ones(4), 0.2);
  EXPECT_NEAR(full.loss, sub.loss, 1e-15);
  for (Index k = 0; k < 4; ++k) {
    EXPECT_NEAR(full.d_log_prob(active[static_cast<std::size_t>(k)]), sub.d_log_prob(k), 1e-15);
  }
  // NaN at a masked sample does not leak either.
  Vec<double> lp_nan = lp;
  lp_nan(1) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_NEAR(ppo_surrogate<double>(lp_nan, old_lp, adv, mask, 0.2).loss, sub.loss, 1e-15);
  // No active sample: zero loss, zero gradient.
  const auto none = ppo_surrogate<double>(lp, old_lp, adv, Vec<double>::Zero(6), 0.2);
  EXPECT_EQ(none.loss, 0.0);
  EXPECT_EQ(none.d_log_prob.norm(), 0.0);
}

TEST(Losses, ShapeMismatchThrows) {
  EXPECT_THROW((void)ppo_surrogate<double>(Vec<double>::Zero(3), Vec<double>::Zero(2), Vec<double>::Zero(3),
                                           Vec<double>::Ones(3), 0.2),
               std::invalid_argument);
  EXPECT_THROW((void)value_loss<double>(Mat<double>::Zero(2, 3), Mat<double>::Zero(2, 3),
                                        Mat<double>::Zero(3, 2), Mat<double>::Ones(2, 3)),
               std::invalid_argument);
}

}  // namespace
}  // namespace hbeam::policy
