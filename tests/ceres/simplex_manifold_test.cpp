// SimplexManifold: Ceres' manifold invariants, exact simplex membership, reachable faces, L-BFGS on
// the simplex, and failure without crashing.

#include "dse/ceres/simplex_manifold.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <numeric>
#include <vector>

#include <ceres/first_order_function.h>
#include <ceres/gradient_problem.h>
#include <ceres/gradient_problem_solver.h>
#include <ceres/manifold_test_utils.h>

#include "dse/rng.hpp"

namespace {

using Eigen::VectorXd;

// A random interior point: every weight at least 0.2 / (1.2 n).
VectorXd interiorPoint(dse::Rng& rng, int n) {
  VectorXd x(n);
  for (int i = 0; i < n; ++i) x[i] = 0.2 + rng.uniform();
  return x / x.sum();
}

// A random point on a random face: about half of the weights exactly 0 (at least one kept).
VectorXd facePoint(dse::Rng& rng, const dse::SimplexManifold& manifold, int n) {
  VectorXd y(n);
  for (int i = 0; i < n; ++i) y[i] = rng.uniform() < 0.5 ? -1.0 : rng.uniform();
  y[static_cast<Eigen::Index>(rng.below(static_cast<std::uint64_t>(n)))] = 1.0;
  VectorXd x(n);
  EXPECT_TRUE(manifold.project(y.data(), x.data()));
  return x;
}

VectorXd randomVector(dse::Rng& rng, int n, double scale) {
  VectorXd v(n);
  for (int i = 0; i < n; ++i) v[i] = scale * rng.normal();
  return v;
}

// Exact membership, checked without trusting the library's arithmetic: every weight >= 0 and an
// integer multiple of 2^-53, the integers add up to 2^53, and the double sum is exactly 1.0 in
// several orders.
void expectExactlyOnSimplex(const VectorXd& w) {
  std::int64_t units = 0;
  for (Eigen::Index i = 0; i < w.size(); ++i) {
    ASSERT_GE(w[i], 0.0) << w.transpose();
    const double scaled = std::ldexp(w[i], 53);
    ASSERT_EQ(scaled, std::floor(scaled)) << "weight " << i << " = " << w[i] << " is off the 2^-53 grid";
    units += static_cast<std::int64_t>(scaled);
  }
  EXPECT_EQ(units, std::int64_t{1} << 53);
  std::vector<double> v(w.data(), w.data() + w.size());
  EXPECT_EQ(std::accumulate(v.begin(), v.end(), 0.0), 1.0);
  EXPECT_EQ(std::accumulate(v.rbegin(), v.rend(), 0.0), 1.0);
  EXPECT_EQ(w.sum(), 1.0);
  std::sort(v.begin(), v.end());
  EXPECT_EQ(std::accumulate(v.begin(), v.end(), 0.0), 1.0);
}

// The Euclidean projection onto the simplex by sorting (Duchi et al. 2008), as an oracle.
VectorXd sortProjection(const VectorXd& y) {
  std::vector<double> u(y.data(), y.data() + y.size());
  std::sort(u.begin(), u.end(), std::greater<>());
  double cumulative = 0.0, tau = 0.0;
  for (std::size_t j = 0; j < u.size(); ++j) {
    cumulative += u[j];
    const double t = (cumulative - 1.0) / static_cast<double>(j + 1);
    if (u[j] - t > 0.0) tau = t;
  }
  return (y.array() - tau).cwiseMax(0.0);
}

TEST(SimplexManifold, CeresInvariantsHoldAtInteriorPoints) {
  using ceres::Vector;
  using namespace ceres;
  dse::Rng rng(1);
  for (const int n : {2, 3, 5, 11}) {
    const dse::SimplexManifold manifold(n);
    EXPECT_EQ(manifold.AmbientSize(), n);
    EXPECT_EQ(manifold.TangentSize(), n - 1);
    for (int trial = 0; trial < 20; ++trial) {
      const Vector x = interiorPoint(rng, n);
      const Vector y = interiorPoint(rng, n);
      const Vector delta = randomVector(rng, n - 1, 0.02 / n);  // keeps x + V delta inside
      EXPECT_THAT_MANIFOLD_INVARIANTS_HOLD(manifold, x, delta, y, 1e-9);
    }
  }
}

TEST(SimplexManifold, JacobianIsAnOrthonormalBasisOfTheSumZeroPlane) {
  for (const int n : {2, 4, 11}) {
    const dse::SimplexManifold manifold(n);
    const VectorXd x = VectorXd::Constant(n, 1.0 / n);
    Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> plus(n, n - 1), minus(n - 1, n);
    ASSERT_TRUE(manifold.PlusJacobian(x.data(), plus.data()));
    ASSERT_TRUE(manifold.MinusJacobian(x.data(), minus.data()));
    EXPECT_LT((plus.transpose() * plus - Eigen::MatrixXd::Identity(n - 1, n - 1)).norm(), 1e-15);
    EXPECT_LT(plus.colwise().sum().cwiseAbs().maxCoeff(), 1e-15);
    EXPECT_TRUE(minus == plus.transpose());
    // A face point has the same Jacobian (the one-sided derivative from inside the simplex).
    VectorXd vertex = VectorXd::Zero(n);
    vertex[0] = 1.0;
    Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> at_vertex(n, n - 1);
    ASSERT_TRUE(manifold.PlusJacobian(vertex.data(), at_vertex.data()));
    EXPECT_TRUE(at_vertex == plus);
  }
}

TEST(SimplexManifold, PlusLandsExactlyOnTheSimplexForAnyStep) {
  dse::Rng rng(2);
  for (const int n : {2, 3, 5, 11, 64}) {
    const dse::SimplexManifold manifold(n);
    for (int trial = 0; trial < 400; ++trial) {
      const VectorXd x = trial % 2 ? interiorPoint(rng, n) : facePoint(rng, manifold, n);
      const double scale = std::pow(10.0, static_cast<double>(trial % 16) - 4.0);  // 1e-4 .. 1e11
      const VectorXd delta = randomVector(rng, n - 1, scale);
      VectorXd w(n);
      ASSERT_TRUE(manifold.Plus(x.data(), delta.data(), w.data()));
      expectExactlyOnSimplex(w);
      // The projection of x + V delta, against the sorting oracle.
      Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> basis(n, n - 1);
      ASSERT_TRUE(manifold.PlusJacobian(x.data(), basis.data()));
      const VectorXd y = x + basis * delta;
      const VectorXd expected = sortProjection(y);
      // Up to the documented zero threshold and grid rounding, both scaled by |y|.
      const double zero_below = n * std::ldexp(std::max(1.0, y.cwiseAbs().maxCoeff()), -53);
      EXPECT_LT((w - expected).cwiseAbs().maxCoeff(), 4 * n * zero_below) << n << " " << scale;
    }
  }
}

TEST(SimplexManifold, PlusOfZeroIsTheIdentityOnGridPoints) {
  dse::Rng rng(3);
  const dse::SimplexManifold manifold(7);
  const VectorXd zero = VectorXd::Zero(6);
  for (int trial = 0; trial < 100; ++trial) {
    VectorXd x = trial % 2 ? interiorPoint(rng, 7) : facePoint(rng, manifold, 7);
    ASSERT_TRUE(manifold.project(x.data(), x.data()));  // onto the grid, in place
    VectorXd w(7);
    ASSERT_TRUE(manifold.Plus(x.data(), zero.data(), w.data()));
    EXPECT_TRUE(w == x);
  }
  // Off-grid input moves by at most 2^-54 per weight, plus the rounding residual (here 1 unit of
  // 2^-53: 3 x round(2^53 / 3) = 2^53 + 1) on one weight.
  const VectorXd third = VectorXd::Constant(3, 1.0 / 3.0);
  VectorXd w(3);
  const VectorXd no_step = VectorXd::Zero(2);
  ASSERT_TRUE(dse::SimplexManifold(3).Plus(third.data(), no_step.data(), w.data()));
  expectExactlyOnSimplex(w);
  const Eigen::ArrayXd moved = (w - third).cwiseAbs().array();
  EXPECT_EQ((moved > std::ldexp(1.0, -54)).count(), 1);
  EXPECT_LE(moved.maxCoeff(), std::ldexp(1.0, -54) + std::ldexp(1.0, -53));
}

TEST(SimplexManifold, AStepPushingAWeightFarNegativeGivesAnExactZero) {
  const dse::SimplexManifold manifold(3);
  const VectorXd x = (VectorXd(3) << 0.3, 0.3, 0.4).finished();
  // The ambient step s (-1, 0.5, 0.5) with s = 10: x + step = (-9.7, 5.3, 5.4), projected (0, 0.45, 0.55).
  const VectorXd target = x + 10.0 * (VectorXd(3) << -1.0, 0.5, 0.5).finished();
  VectorXd delta(2), w(3);
  ASSERT_TRUE(manifold.Minus(target.data(), x.data(), delta.data()));
  ASSERT_TRUE(manifold.Plus(x.data(), delta.data(), w.data()));
  EXPECT_EQ(w[0], 0.0);
  EXPECT_NEAR(w[1], 0.45, 4e-15);
  EXPECT_NEAR(w[2], 0.55, 4e-15);
  expectExactlyOnSimplex(w);
  // A huge step along one tangent direction ends on a vertex: all other weights exactly 0.
  const VectorXd huge = (VectorXd(2) << 0.0, -1e12).finished();  // -V(:,1) points at the last vertex
  ASSERT_TRUE(manifold.Plus(x.data(), huge.data(), w.data()));
  EXPECT_EQ(w, (VectorXd(3) << 0.0, 0.0, 1.0).finished());
}

// f(w) = 0.5 (w - t)' diag(a) (w - t).
class WeightedDistance final : public ceres::FirstOrderFunction {
 public:
  WeightedDistance(VectorXd target, VectorXd scale) : target_(std::move(target)), scale_(std::move(scale)) {}
  bool Evaluate(const double* w, double* cost, double* gradient) const override {
    const Eigen::Map<const VectorXd> x(w, target_.size());
    const VectorXd r = x - target_;
    cost[0] = 0.5 * r.dot(scale_.cwiseProduct(r));
    if (gradient) Eigen::Map<VectorXd>(gradient, target_.size()) = scale_.cwiseProduct(r);
    return true;
  }
  int NumParameters() const override { return static_cast<int>(target_.size()); }

 private:
  VectorXd target_, scale_;
};

ceres::GradientProblemSolver::Summary minimise(const VectorXd& target, const VectorXd& scale, VectorXd& w,
                                               ceres::LineSearchDirectionType direction = ceres::LBFGS,
                                               int restarts = 0) {
  ceres::GradientProblem problem(new WeightedDistance(target, scale),
                                 new dse::SimplexManifold(static_cast<int>(target.size())));
  ceres::GradientProblemSolver::Options options;
  options.logging_type = ceres::SILENT;
  options.line_search_direction_type = direction;
  options.max_num_iterations = 500;
  options.function_tolerance = 1e-14;
  options.parameter_tolerance = 1e-14;
  options.gradient_tolerance = 1e-12;
  ceres::GradientProblemSolver::Summary summary;
  for (int run = 0; run <= restarts; ++run) {
    ceres::Solve(options, problem, w.data(), &summary);
    if (!(summary.final_cost < summary.initial_cost)) break;
  }
  return summary;
}

// The largest violation of the KKT conditions of min f on the simplex at w: the gradient is equal
// (to lambda) on the support and not below lambda off it.
double kktResidual(const VectorXd& w, const VectorXd& gradient) {
  double lambda = 0.0;
  int support = 0;
  for (Eigen::Index i = 0; i < w.size(); ++i)
    if (w[i] > 0.0) lambda += gradient[i], ++support;
  lambda /= support;
  double worst = 0.0;
  for (Eigen::Index i = 0; i < w.size(); ++i)
    worst = std::max(worst, w[i] > 0.0 ? std::abs(gradient[i] - lambda) : std::max(0.0, lambda - gradient[i]));
  return worst;
}

TEST(SimplexManifold, LbfgsReachesAMinimumOnAFaceWithExactZeros) {
  // t outside the simplex; its projection (the minimiser) is (0.65, 0.35, 0, 0).
  const VectorXd target = (VectorXd(4) << 0.8, 0.5, -0.3, 0.05).finished();
  VectorXd w = VectorXd::Constant(4, 0.25);
  const auto summary = minimise(target, VectorXd::Ones(4), w);
  EXPECT_EQ(summary.termination_type, ceres::CONVERGENCE) << summary.FullReport();
  EXPECT_EQ(w[2], 0.0);
  EXPECT_EQ(w[3], 0.0);
  EXPECT_NEAR(w[0], 0.65, 1e-12);
  EXPECT_NEAR(w[1], 0.35, 1e-12);
  expectExactlyOnSimplex(w);
}

TEST(SimplexManifold, SolversReachTheKktPointOfIllConditionedProblems) {
  // f = 0.5 (w - t)' diag(a) (w - t) with a spread over 2.6 decades and t far enough out that the
  // minimiser is on a face; a third of the runs start on a vertex. Checked by the KKT conditions.
  dse::Rng rng(12);
  int on_a_face = 0, lbfgs_ok = 0;
  for (const int n : {3, 5, 11}) {
    for (int trial = 0; trial < 20; ++trial) {
      VectorXd target(n), scale(n), w(n);
      for (int i = 0; i < n; ++i) target[i] = 1.0 / n + 0.5 * rng.normal(), scale[i] = std::exp(rng.uniform(-3, 3));
      VectorXd start = trial % 3 ? interiorPoint(rng, n) : VectorXd::Unit(n, static_cast<Eigen::Index>(rng.below(n)));
      w = start;
      minimise(target, scale, w, ceres::NONLINEAR_CONJUGATE_GRADIENT, 3);
      EXPECT_LT(kktResidual(w, scale.cwiseProduct(w - target)), 1e-6) << n << " " << trial;
      expectExactlyOnSimplex(w);
      on_a_face += (w.array() == 0.0).any();
      w = start;
      minimise(target, scale, w, ceres::LBFGS, 3);
      lbfgs_ok += kktResidual(w, scale.cwiseProduct(w - target)) < 1e-6;
    }
  }
  EXPECT_GT(on_a_face, 40);
  // L-BFGS' curvature pairs mix in the blocked directions: restarted, it still misses a few.
  EXPECT_GE(lbfgs_ok, 57) << "of 60";
}

TEST(SimplexManifold, TangentGradientOnAFaceIsTheSteepestFeasibleDescent) {
  // d = -V g_t must be the projection of -a onto the tangent cone K = {sum v = 0, v_Z >= 0}:
  // d in K, r = -a - d orthogonal to d and in the polar cone (r constant c on the free weights,
  // r_z <= c on the zero weights Z).
  dse::Rng rng(6);
  const int n = 6;
  const dse::SimplexManifold manifold(n);
  int lifted = 0;
  for (int trial = 0; trial < 200; ++trial) {
    const VectorXd x = facePoint(rng, manifold, n);
    const VectorXd a = randomVector(rng, n, 1.0);
    VectorXd tangent(n - 1);
    ASSERT_TRUE(manifold.RightMultiplyByPlusJacobian(x.data(), 1, a.data(), tangent.data()));
    Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> basis(n, n - 1);
    ASSERT_TRUE(manifold.PlusJacobian(x.data(), basis.data()));
    const VectorXd d = -(basis * tangent);
    const VectorXd r = -a - d;
    EXPECT_NEAR(d.sum(), 0.0, 1e-14);
    EXPECT_NEAR(r.dot(d), 0.0, 1e-14);
    double c = 0.0;
    int free = 0;
    for (int i = 0; i < n; ++i)
      if (x[i] > 0.0) c += r[i], ++free;
    c /= free;
    for (int i = 0; i < n; ++i) {
      if (x[i] > 0.0) {
        EXPECT_NEAR(r[i], c, 1e-14);
      } else {
        EXPECT_GE(d[i], -1e-15);
        EXPECT_LE(r[i], c + 1e-14);
        lifted += d[i] > 1e-12;
      }
    }
    // A row that pushes no zero weight down gets exactly a V.
    const VectorXd linear = basis.transpose() * a;
    if (((x.array() > 0.0) || (a.array() <= a.mean())).all()) {
      EXPECT_LT((tangent - linear).norm(), 1e-14);
    }
  }
  EXPECT_GT(lifted, 50);  // both branches of the cone were exercised
}

TEST(SimplexManifold, LbfgsLeavesAVertexWhenTheMinimumIsInside) {
  // Starting on a vertex the gradient lifts the zero weights: the Jacobian is V on faces too.
  const VectorXd target = (VectorXd(3) << 0.2, 0.3, 0.5).finished();
  VectorXd w = (VectorXd(3) << 1.0, 0.0, 0.0).finished();
  const auto summary = minimise(target, VectorXd::Ones(3), w);
  EXPECT_EQ(summary.termination_type, ceres::CONVERGENCE) << summary.FullReport();
  EXPECT_LT((w - target).cwiseAbs().maxCoeff(), 1e-9);
}

TEST(SimplexManifold, InvalidInputReturnsFalseWithoutCrashing) {
  const dse::SimplexManifold manifold(3);
  const VectorXd ok = VectorXd::Constant(3, 1.0 / 3.0);
  const VectorXd zero = VectorXd::Zero(2);
  VectorXd out(3), tangent(2);
  double jacobian[6];
  for (const VectorXd& bad :
       {(VectorXd(3) << 0.5, 0.5, NAN).finished(), (VectorXd(3) << 1.1, -0.1, 0.0).finished(),
        (VectorXd(3) << 0.5, 0.5, 0.5).finished(), (VectorXd(3) << INFINITY, 0.0, 0.0).finished()}) {
    EXPECT_FALSE(manifold.contains(bad.data()));
    EXPECT_FALSE(manifold.Plus(bad.data(), zero.data(), out.data()));
    EXPECT_FALSE(manifold.PlusJacobian(bad.data(), jacobian));
    EXPECT_FALSE(manifold.MinusJacobian(bad.data(), jacobian));
    EXPECT_FALSE(manifold.Minus(ok.data(), bad.data(), tangent.data()));
    EXPECT_FALSE(manifold.RightMultiplyByPlusJacobian(bad.data(), 1, ok.data(), tangent.data()));
  }
  const VectorXd bad_delta = (VectorXd(2) << 0.0, NAN).finished();
  EXPECT_FALSE(manifold.Plus(ok.data(), bad_delta.data(), out.data()));
  const VectorXd overflow = (VectorXd(2) << 1.7e308, 1.7e308).finished();
  EXPECT_FALSE(manifold.Plus(ok.data(), overflow.data(), out.data()));
  const VectorXd bad_y = (VectorXd(3) << 0.0, NAN, 0.0).finished();
  EXPECT_FALSE(manifold.Minus(bad_y.data(), ok.data(), tangent.data()));
  EXPECT_FALSE(manifold.project(bad_y.data(), out.data()));
  // Within the tolerance is accepted.
  const VectorXd close = (VectorXd(3) << 0.5 + 1e-10, 0.5, 0.0).finished();
  EXPECT_TRUE(manifold.Plus(close.data(), zero.data(), out.data()));
  expectExactlyOnSimplex(out);
  // A solver started off the simplex fails cleanly.
  VectorXd w = (VectorXd(3) << 0.5, 0.5, 0.5).finished();
  const auto summary = minimise(VectorXd::Zero(3), VectorXd::Ones(3), w);
  EXPECT_EQ(summary.termination_type, ceres::FAILURE);
  EXPECT_FALSE(summary.IsSolutionUsable());
  EXPECT_THROW(dse::SimplexManifold(1), dse::InvalidArgument);
  EXPECT_THROW(dse::SimplexManifold(0), dse::InvalidArgument);
}

}  // namespace
