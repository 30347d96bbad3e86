// MMD-FK with a single-precision kernel: FkKernel takes any floating-point Kernel (the concept
// advertises float), computes distances in double and evaluates the kernel in float, so its
// values and gradients agree with the double kernel's to float precision.
#include <gtest/gtest.h>

#include "dse/kinematics/fr3.hpp"
#include "dse/mmd/fk_features.hpp"
#include "dse/mmd/fk_kernel.hpp"
#include "dse/mmd/gaussian_kernel.hpp"
#include "dse/mmd/mmd.hpp"
#include "dse/mmd/rational_quadratic_kernel.hpp"
#include "dse/rng.hpp"

namespace {

dse::FkFeatures randomFeatures(const dse::SerialChain<double>& chain, dse::Index count, double spread,
                               std::uint64_t seed) {
  dse::Batch<double> q(count, 4 * 7);
  dse::Rng rng(seed);
  for (dse::Index i = 0; i < count; ++i)
    for (dse::Index k = 0; k < 4; ++k)
      for (dse::Index j = 0; j < 7; ++j) q(i, k * 7 + j) = dse::fr3ReadyPose()[j] + spread * rng.normal();
  return dse::computeFkFeatures(chain, q, 4);
}

template <template <class> class Kern>
void expectFloatAgreesWithDouble() {
  const dse::SerialChain<double> chain = dse::fr3Chain<double>();
  const dse::FkFeatures x = randomFeatures(chain, 12, 0.1, 1), y = randomFeatures(chain, 9, 0.12, 2);
  const dse::FkKernel<Kern<double>> kd(Kern<double>(40.0), x);
  const dse::FkKernel<Kern<float>> kf(Kern<float>(40.0f), x);
  const Eigen::MatrixXd gd = kd.gram(x.positions, y.positions), gf = kf.gram(x.positions, y.positions);
  EXPECT_LT((gd - gf).cwiseAbs().maxCoeff(), 1e-6);
  EXPECT_GT((gd - gf).cwiseAbs().maxCoeff(), 0.0);  // float really ran: the values differ in the last bits

  dse::MmdFkObjective<Kern<double>> od(kd, y.positions);
  dse::MmdFkObjective<Kern<float>> of(kf, y.positions);
  typename dse::MmdFkObjective<Kern<double>>::Workspace wd;
  typename dse::MmdFkObjective<Kern<float>>::Workspace wf;
  dse::Batch<double> grad_d(x.positions.rows(), x.positions.cols()), grad_f = grad_d;
  const double vd = od.valueAndGradient(x.positions, grad_d, wd);
  const double vf = of.valueAndGradient(x.positions, grad_f, wf);
  EXPECT_NEAR(vf, vd, 1e-6 * (1.0 + std::abs(vd)));
  EXPECT_LT((grad_f - grad_d).cwiseAbs().maxCoeff(), 1e-5 * (1.0 + grad_d.cwiseAbs().maxCoeff()));
  EXPECT_GT(std::abs(vd), 1e-4);  // a real discrepancy between the sets, not 0 ~ 0
}

TEST(FkKernelPrecision, FloatRationalQuadraticAgreesWithDouble) {
  expectFloatAgreesWithDouble<dse::RationalQuadraticKernel>();
}
TEST(FkKernelPrecision, FloatGaussianAgreesWithDouble) { expectFloatAgreesWithDouble<dse::GaussianKernel>(); }

}  // namespace
