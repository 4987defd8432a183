#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "hbeam/policy/optimizers.hpp"

namespace hbeam::policy {
namespace {

TEST(RmsProp, TwoStepsOnHandNumbers) {
  // lr 0.1, alpha 0.99, eps 1e-5, g = 0.5 twice:
  //  v1 = 0.01 * 0.25 = 0.0025, p1 = 1 - 0.1*0.5/(0.05 + 1e-5) = 0.00019996000799...
  //  v2 = 0.99 v1 + 0.0025 = 0.004975, p2 = p1 - 0.05/(sqrt(0.004975) + 1e-5)
  RmsPropConfig cfg;
  cfg.lr = 0.1;
  RmsProp<double> opt(1, cfg);
  std::vector<double> p{1.0};
  const std::vector<double> g{0.5};
  opt.step(p, g);
  EXPECT_NEAR(opt.square_avg()[0], 0.0025, 1e-16);
  EXPECT_NEAR(p[0], 0.00019996000799848979, 1e-15);
  opt.step(p, g);
  EXPECT_NEAR(opt.square_avg()[0], 0.004975, 1e-17);
  EXPECT_NEAR(p[0], -0.7085807567346232, 1e-14);
}

TEST(RmsProp, FloatAgreesWithDouble) {
  RmsProp<float> opt(2);
  std::vector<float> p{1.0F, -2.0F};
  const std::vector<float> g{0.3F, -0.1F};
  opt.step(p, g);
  // Step size lr * g / (sqrt(0.01) |g| + eps) = 7e-4 * 10 / (1 + eps/(0.1|g|)).
  EXPECT_NEAR(p[0], 1.0 - 7e-3 / (1.0 + 1e-5 / 0.03), 1e-6);
  EXPECT_NEAR(p[1], -2.0 + 7e-3 / (1.0 + 1e-5 / 0.01), 1e-6);
}

TEST(Adam, TwoStepsOnHandNumbers) {
  // lr 0.1: step 1 has m_hat = g, v_hat = g^2, so p1 = 1 - 0.1 * 0.5 / (0.5 + 1e-8).
  // step 2 (g = -0.25): m = 0.02, v = 0.00031225, bias1 = 0.19, bias2 = 0.001999.
  AdamConfig cfg;
  cfg.lr = 0.1;
  Adam<double> opt(1, cfg);
  std::vector<double> p{1.0};
  opt.step(p, std::vector<double>{0.5});
  EXPECT_NEAR(p[0], 0.9000000019999999, 1e-15);
  opt.step(p, std::vector<double>{-0.25});
  EXPECT_NEAR(p[0], 0.8733662987078462, 1e-14);
  EXPECT_EQ(opt.steps(), 2);
}

TEST(Optimizers, SizeMismatchThrows) {
  RmsProp<double> r(3);
  Adam<double> a(3);
  std::vector<double> p(2);
  std::vector<double> g(3);
  EXPECT_THROW(r.step(p, g), std::invalid_argument);
  EXPECT_THROW(a.step(p, g), std::invalid_argument);
}

TEST(ClipGradNorm, ScalesDownOnlyAboveTheLimitAndReturnsThePreClipNorm) {
  std::vector<double> g{3.0, 4.0};
  EXPECT_DOUBLE_EQ(clip_grad_norm<double>(g, 10.0), 5.0);
  EXPECT_EQ(g, (std::vector<double>{3.0, 4.0}));
  EXPECT_DOUBLE_EQ(clip_grad_norm<double>(g, 1.0), 5.0);
  const double c = 1.0 / (5.0 + 1e-6);
  EXPECT_DOUBLE_EQ(g[0], 3.0 * c);
  EXPECT_DOUBLE_EQ(g[1], 4.0 * c);
  std::vector<float> gf{0.0F, 0.0F};
  EXPECT_EQ(clip_grad_norm<float>(gf, 1.0F), 0.0F);
}

TEST(LinearLrSchedule, DecaysLinearlyAndClamps) {
  const LinearLrSchedule s(1e-3, 0.0, 100);
  EXPECT_DOUBLE_EQ(s.at(0), 1e-3);
  EXPECT_DOUBLE_EQ(s.at(25), 7.5e-4);
  EXPECT_DOUBLE_EQ(s.at(100), 0.0);
  EXPECT_DOUBLE_EQ(s.at(250), 0.0);
  EXPECT_DOUBLE_EQ(s.at(-3), 1e-3);
  const LinearLrSchedule floor(5e-4, 1e-4, 4);
  EXPECT_DOUBLE_EQ(floor.at(2), 3e-4);
  EXPECT_THROW(LinearLrSchedule(1e-3, 0.0, 0), std::invalid_argument);
}

}  // namespace
}  // namespace hbeam::policy
