#include "dse/testing/kernel_properties.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "dse/mmd/gaussian_kernel.hpp"
#include "dse/mmd/rational_quadratic_kernel.hpp"

#if __has_include(<ceres/jet.h>)
#include <ceres/jet.h>
#define DSE_TEST_HAS_JET 1
#endif

namespace {

using ::testing::HasSubstr;

// Kernels broken in one property each, on the rational quadratic k = (1 + gamma / 2 r2)^-2.
template <class Scalar_>
struct WrongSignDerivativeKernel {
  using Scalar = Scalar_;
  Scalar g;
  Scalar gamma() const { return g; }
  Scalar value(const Scalar& r2) const {
    const Scalar u = Scalar(1) / (Scalar(1) + g / Scalar(2) * r2);
    return u * u;
  }
  Scalar derivative(const Scalar& r2) const {  // should be -gamma u^3
    const Scalar u = Scalar(1) / (Scalar(1) + g / Scalar(2) * r2);
    return g * u * u * u;
  }
};

struct HalfAtZeroKernel {  // 0.5 k: in (0, 1] and consistent, but k(0) = 0.5
  using Scalar = double;
  double g;
  double gamma() const { return g; }
  double value(double r2) const { return 0.5 / std::pow(1.0 + g / 2 * r2, 2); }
  double derivative(double r2) const { return -0.5 * g / std::pow(1.0 + g / 2 * r2, 3); }
};

struct QuadraticKernel {  // 1 - gamma / 2 r2: not positive definite (and negative far out)
  using Scalar = double;
  double g;
  double gamma() const { return g; }
  double value(double r2) const { return 1.0 - g / 2 * r2; }
  double derivative(double) const { return -g / 2; }
};

// exp(-(gamma / 2 r2)^2) = exp(-|x|^4 ...): in (0, 1], decreasing, its derivative right, but
// exp(-|x|^p) is positive definite only for p <= 2.
struct QuarticExponentialKernel {
  using Scalar = double;
  double g;
  double gamma() const { return g; }
  double value(double r2) const { return std::exp(-std::pow(g / 2 * r2, 2)); }
  double derivative(double r2) const { return -g * g / 2 * r2 * value(r2); }
};

struct IncreasingKernel {  // 2 - k: k(0) = 1 and consistent, but growing towards 2
  using Scalar = double;
  double g;
  double gamma() const { return g; }
  double value(double r2) const { return 2.0 - std::exp(-g / 2 * r2); }
  double derivative(double r2) const { return g / 2 * std::exp(-g / 2 * r2); }
};

struct OscillatingKernel {  // (3 + cos(sqrt(gamma r2))) / 4: in [1/2, 1], but rising again past pi^2 / gamma
  using Scalar = double;
  double g;
  double gamma() const { return g; }
  double value(double r2) const { return 0.75 + 0.25 * std::cos(std::sqrt(g * r2)); }
  double derivative(double r2) const {
    const double s = std::sqrt(g * r2);
    return s == 0.0 ? -g / 8 : -0.25 * std::sin(s) * g / (2 * s);
  }
};

struct ZeroGammaKernel {
  using Scalar = float;
  float gamma() const { return 0.0f; }
  float value(float) const { return 1.0f; }
  float derivative(float) const { return 0.0f; }
};

std::string message(const ::testing::AssertionResult& r) { return r.message(); }

// The number printed right after `marker` in text (NaN if the marker is missing).
double numberAfter(const std::string& text, const std::string& marker) {
  const auto at = text.find(marker);
  if (at == std::string::npos) return std::numeric_limits<double>::quiet_NaN();
  return std::stod(text.substr(at + marker.size()));
}

TEST(KernelProperties, RationalQuadraticHolds) {
  for (const double gamma : {0.5, 2.0, 100.0, 1e4}) {
    EXPECT_TRUE(dse::testing::kernelPropertiesHold(dse::RationalQuadraticKernel<double>(gamma))) << gamma;
    EXPECT_TRUE(dse::testing::kernelPropertiesHold(dse::RationalQuadraticKernel<float>(float(gamma)))) << gamma;
  }
}

TEST(KernelProperties, GaussianHolds) {
  for (const double gamma : {0.5, 2.0, 100.0, 1e4}) {
    EXPECT_TRUE(dse::testing::kernelPropertiesHold(dse::GaussianKernel<double>(gamma))) << gamma;
    EXPECT_TRUE(dse::testing::kernelPropertiesHold(dse::GaussianKernel<float>(float(gamma)))) << gamma;
  }
  // Other seeds and a wider cloud of points (far entries near 0, the Gram matrix near identity).
  EXPECT_TRUE(dse::testing::kernelPropertiesHold(dse::GaussianKernel<double>(3.0), {.gram_scale = 4.0, .seed = 7}));
  EXPECT_TRUE(dse::testing::kernelPropertiesHold(dse::RationalQuadraticKernel<float>(3.0f), {.gram_points = 80}));
}

TEST(KernelProperties, TheShippedKernelsHaveTheAdvertisedValues) {
  // The checks read the kernels through these numbers: k(0) = 1, k(2 / gamma) = 1/4 (RQ),
  // exp(-1) (Gaussian).
  const dse::RationalQuadraticKernel<double> rq(2.0);
  const dse::GaussianKernel<double> gauss(2.0);
  EXPECT_EQ(rq.value(0.0), 1.0);
  EXPECT_DOUBLE_EQ(rq.value(1.0), 0.25);
  EXPECT_DOUBLE_EQ(rq.derivative(1.0), -2.0 / 8.0);
  EXPECT_DOUBLE_EQ(gauss.value(1.0), std::exp(-1.0));
  EXPECT_DOUBLE_EQ(gauss.derivative(1.0), -std::exp(-1.0));
}

TEST(KernelProperties, WrongSignDerivativeFails) {
  for (const auto& r : {dse::testing::kernelPropertiesHold(WrongSignDerivativeKernel<double>{2.0}),
                        dse::testing::kernelPropertiesHold(WrongSignDerivativeKernel<float>{2.0f})}) {
    EXPECT_FALSE(r);
    EXPECT_THAT(message(r), HasSubstr("kernelDerivativeMatchesCentralDifferences at r2 = ")) << message(r);
    // At the first r2 (one step above 0): +gamma u^3 against the true -gamma u^3, u ~ 1.
    const double analytic = numberAfter(message(r), "derivative is ");
    EXPECT_NEAR(analytic, 2.0, 0.02) << message(r);
    EXPECT_NEAR(numberAfter(message(r), "central difference "), -analytic, 1e-3) << message(r);
  }
}

TEST(KernelProperties, ValueAtZeroNotOneFails) {
  const auto r = dse::testing::kernelPropertiesHold(HalfAtZeroKernel{2.0});
  EXPECT_FALSE(r);
  EXPECT_THAT(message(r), HasSubstr("kernelValueAtZeroIsOne: value(0) is 0.5, expected 1")) << message(r);
}

TEST(KernelProperties, NonPositiveDefiniteFails) {
  // 1 - gamma / 2 r2 leaves (0, 1] at r2 = 2 / gamma, the first check to see it...
  const auto quadratic = dse::testing::kernelPropertiesHold(QuadraticKernel{2.0});
  EXPECT_FALSE(quadratic);
  EXPECT_THAT(message(quadratic), HasSubstr("kernelValuesAreValid at r2 = 1: value 0 is outside (0, 1]"))
      << message(quadratic);

  // ...and its Gram matrix is indefinite: Gram = 1 1^T - gamma / 2 D, D the squared distances,
  // whose eigenvalues are far below 0 for points a unit apart.
  dse::Rng rng(3);
  Eigen::Matrix3Xd points(3, 20);
  for (Eigen::Index j = 0; j < points.cols(); ++j)
    for (Eigen::Index i = 0; i < 3; ++i) points(i, j) = rng.normal();
  const auto gram = dse::testing::kernelGramMatrixIsPositiveSemidefinite(QuadraticKernel{2.0}, points, 1e-9);
  EXPECT_FALSE(gram);
  EXPECT_THAT(message(gram), HasSubstr("kernelGramMatrixIsPositiveSemidefinite: the Gram matrix of 20 points has "
                                       "the eigenvalue -"))
      << message(gram);
  // The same points pass for a true kernel.
  EXPECT_TRUE(dse::testing::kernelGramMatrixIsPositiveSemidefinite(dse::GaussianKernel<double>(2.0), points, 1e-9));

  // exp(-(gamma / 2 r2)^2) passes every check but the Gram matrix's.
  const auto quartic = dse::testing::kernelPropertiesHold(QuarticExponentialKernel{2.0});
  EXPECT_FALSE(quartic);
  EXPECT_THAT(message(quartic), HasSubstr("kernelGramMatrixIsPositiveSemidefinite: the Gram matrix of 40 points has "
                                          "the eigenvalue -"))
      << message(quartic);
}

TEST(KernelProperties, IncreasingKernelFails) {
  const auto r = dse::testing::kernelPropertiesHold(IncreasingKernel{2.0});
  EXPECT_FALSE(r);
  EXPECT_THAT(message(r), HasSubstr("kernelValuesAreValid at r2 = ")) << message(r);
  EXPECT_THAT(message(r), HasSubstr("is outside (0, 1]")) << message(r);
}

TEST(KernelProperties, NonMonotoneKernelFails) {
  // Grid step 20 / 200 / gamma = 0.05; cos(sqrt(2 r2)) turns up past r2 = pi^2 / 2 = 4.93, so the
  // first rise is at r2 = 5.
  const auto r = dse::testing::kernelPropertiesHold(OscillatingKernel{2.0});
  EXPECT_FALSE(r);
  EXPECT_THAT(message(r), HasSubstr("kernelValuesAreValid at r2 = 5")) << message(r);
  EXPECT_THAT(message(r), HasSubstr("exceeds the value at r2 = 4.9")) << message(r);
  EXPECT_THAT(message(r), HasSubstr("(the kernel must be non-increasing in r2)")) << message(r);
}

TEST(KernelProperties, ZeroGammaFails) {
  const auto r = dse::testing::kernelPropertiesHold(ZeroGammaKernel{});
  EXPECT_FALSE(r);
  EXPECT_THAT(message(r), HasSubstr("kernelGammaIsValid: gamma() is 0, expected finite and > 0")) << message(r);
}

TEST(KernelProperties, ThrowingKernelFailsInsteadOfCrashing) {
  // The shipped kernels throw on a bad gamma at construction; a kernel that throws later fails the
  // property it was called in.
  struct Throwing {
    using Scalar = double;
    double gamma() const { return 1.0; }
    double value(double r2) const {
      if (r2 > 1.0) throw std::runtime_error("out of range");
      return 1.0;
    }
    double derivative(double) const { return 0.0; }
  };
  const auto r = dse::testing::kernelPropertiesHold(Throwing{});
  EXPECT_FALSE(r);
  EXPECT_THAT(message(r), HasSubstr("kernelValuesAreValid: threw out of range")) << message(r);
}

#ifdef DSE_TEST_HAS_JET
TEST(KernelProperties, JetKernelsHold) {
  using Jet1 = ceres::Jet<double, 1>;
  using Jet3 = ceres::Jet<double, 3>;
  EXPECT_TRUE(dse::testing::kernelPropertiesHold(dse::RationalQuadraticKernel<Jet1>(Jet1(2.0))));
  EXPECT_TRUE(dse::testing::kernelPropertiesHold(dse::GaussianKernel<Jet3>(Jet3(100.0))));
}

TEST(KernelProperties, JetWrongSignDerivativeFailsAutodiff) {
  using Jet = ceres::Jet<double, 2>;
  const WrongSignDerivativeKernel<Jet> broken{Jet(2.0)};
  const std::vector<double> r2{0.0, 0.5, 1.0};
  const auto r = dse::testing::kernelDerivativeMatchesAutodiff(broken, r2, 1e-12);
  EXPECT_FALSE(r);
  EXPECT_THAT(message(r), HasSubstr("kernelDerivativeMatchesAutodiff at r2 = 0: the Jet part of value is -2, "
                                    "derivative 2"))
      << message(r);
  EXPECT_TRUE(dse::testing::kernelDerivativeMatchesAutodiff(dse::RationalQuadraticKernel<Jet>(Jet(2.0)), r2, 1e-12));
}
#endif

}  // namespace
