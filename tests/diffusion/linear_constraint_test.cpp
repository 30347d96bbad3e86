#include "dse/diffusion/linear_constraint.hpp"

#include <gtest/gtest.h>

#include <Eigen/Dense>

#include "dse/diffusion/gaussian_score_model.hpp"
#include "dse/diffusion/noise_tape.hpp"
#include "dse/diffusion/sampler.hpp"
#include "dse/diffusion/sampling_plan.hpp"
#include "dse/error.hpp"
#include "dse/rng.hpp"
#include "dse/thread_pool.hpp"

namespace {

using dse::Batch;
using dse::Index;

Eigen::MatrixXd randomMatrix(Index rows, Index cols, std::uint64_t seed) {
  dse::Rng rng(seed);
  Eigen::MatrixXd m(rows, cols);
  for (Index i = 0; i < rows; ++i)
    for (Index j = 0; j < cols; ++j) m(i, j) = rng.normal();
  return m;
}

// The oracle: the KKT system of min |x' - x|^2 + sum_soft (C x' - d)^2 / s subject to the exact
// equations, solved as one dense system (not the constraint's Woodbury form).
Eigen::VectorXd kktSolution(const Eigen::MatrixXd& C, const Eigen::VectorXd& softness, const Eigen::VectorXd& x,
                            const Eigen::VectorXd& d) {
  const Index D = C.cols();
  std::vector<Index> exact, soft;
  for (Index m = 0; m < C.rows(); ++m) (softness.size() == 0 || softness[m] == 0.0 ? exact : soft).push_back(m);
  const auto E = static_cast<Index>(exact.size());
  Eigen::MatrixXd H = Eigen::MatrixXd::Identity(D, D);
  Eigen::VectorXd g = x;
  for (const Index m : soft) {
    H += C.row(m).transpose() * C.row(m) / softness[m];
    g += C.row(m).transpose() * d[m] / softness[m];
  }
  Eigen::MatrixXd K = Eigen::MatrixXd::Zero(D + E, D + E);
  Eigen::VectorXd rhs(D + E);
  K.topLeftCorner(D, D) = H;
  rhs.head(D) = g;
  for (Index e = 0; e < E; ++e) {
    K.block(D + e, 0, 1, D) = C.row(exact[static_cast<std::size_t>(e)]);
    K.block(0, D + e, D, 1) = C.row(exact[static_cast<std::size_t>(e)]).transpose();
    rhs[D + e] = d[exact[static_cast<std::size_t>(e)]];
  }
  return K.fullPivLu().solve(rhs).head(D);
}

TEST(LinearConstraint, ExactEquationsHoldAfterTheProjectionWhichIsTheNearestPoint) {
  const Index D = 9, M = 4, B = 5;
  const Eigen::MatrixXd C = randomMatrix(M, D, 1);
  dse::LinearConstraint<double> constraint(C, B);
  EXPECT_EQ(constraint.numEquations(), M);
  EXPECT_EQ(constraint.dim(), D);
  EXPECT_EQ(constraint.rows(), B);
  const Eigen::MatrixXd d = randomMatrix(B, M, 2);
  constraint.targets() = d;
  Batch<double> x = randomMatrix(B, D, 3);
  const Batch<double> before = x;
  dse::Vector<double> scratch;
  constraint.project(0, x, scratch);
  for (Index i = 0; i < B; ++i) {
    EXPECT_LE((C * x.row(i).transpose() - d.row(i).transpose()).norm(), 1e-12) << "row " << i;
    const Eigen::VectorXd oracle = kktSolution(C, {}, before.row(i).transpose(), d.row(i).transpose());
    EXPECT_LE((x.row(i).transpose() - oracle).norm(), 1e-12) << "row " << i;
  }
  // A projection: once on the set, it stays.
  const Batch<double> once = x;
  constraint.project(0, x, scratch);
  EXPECT_LE((x - once).cwiseAbs().maxCoeff(), 1e-13);
}

TEST(LinearConstraint, SoftEquationsTradeTheirResidualAgainstTheChange) {
  const Index D = 6, M = 5;
  const Eigen::MatrixXd C = randomMatrix(M, D, 4);
  Eigen::VectorXd softness(M);
  softness << 0.0, 0.5, 2.0, 0.0, 1e-3;
  dse::LinearConstraint<double> constraint(C, 1, softness);
  const Eigen::VectorXd d = randomMatrix(M, 1, 5).col(0);
  constraint.targets().row(0) = d.transpose();
  Batch<double> x = randomMatrix(1, D, 6);
  const Eigen::VectorXd oracle = kktSolution(C, softness, x.row(0).transpose(), d);
  dse::Vector<double> scratch;
  constraint.project(0, x, scratch);
  EXPECT_LE((x.row(0).transpose() - oracle).norm(), 1e-10);
  const Eigen::VectorXd residual = C * x.row(0).transpose() - d;
  EXPECT_LE(std::abs(residual[0]), 1e-12);  // exact
  EXPECT_LE(std::abs(residual[3]), 1e-12);
  EXPECT_GT(std::abs(residual[2]), 1e-3);  // soft: a residual is left
  // Softer equations pull less: the softest leaves the largest residual relative to before.
  const Eigen::VectorXd before = C * randomMatrix(1, D, 6).row(0).transpose() - d;
  EXPECT_LT(std::abs(residual[4] / before[4]), std::abs(residual[2] / before[2]));
}

TEST(LinearConstraint, SoftEquationsMayBeDependentAndMoreThanTheUnknowns) {
  Eigen::MatrixXd C = randomMatrix(5, 3, 7);
  C.row(4) = C.row(3);  // dependent, and 5 equations on 3 unknowns
  Eigen::VectorXd softness = Eigen::VectorXd::Constant(5, 0.1);
  softness[0] = 0.0;
  dse::LinearConstraint<double> constraint(C, 1, softness);
  constraint.targets().row(0) << 1, 2, 3, 4, 4;
  Batch<double> x = Batch<double>::Zero(1, 3);
  dse::Vector<double> scratch;
  constraint.project(0, x, scratch);
  const Eigen::VectorXd oracle = kktSolution(C, softness, Eigen::VectorXd::Zero(3),
                                             Eigen::VectorXd((Eigen::VectorXd(5) << 1, 2, 3, 4, 4).finished()));
  EXPECT_LE((x.row(0).transpose() - oracle).norm(), 1e-10);
}

TEST(LinearConstraint, RowsUseTheirOwnTargets) {
  const Eigen::MatrixXd C = randomMatrix(2, 4, 8);
  dse::LinearConstraint<double> constraint(C, 6);
  constraint.targets() = randomMatrix(6, 2, 9);
  Batch<double> whole = randomMatrix(6, 4, 10);
  Batch<double> part = whole.middleRows(2, 3);
  dse::Vector<double> scratch;
  constraint.project(0, whole, scratch);
  constraint.project(2, part, scratch);  // rows 2 .. 4 of the batch
  EXPECT_LE((part - whole.middleRows(2, 3)).cwiseAbs().maxCoeff(), 1e-14);
}

TEST(LinearConstraint, RejectsBadInput) {
  const Eigen::MatrixXd C = randomMatrix(3, 4, 11);
  Eigen::MatrixXd dependent = C;
  dependent.row(2) = 2.0 * dependent.row(0);
  EXPECT_THROW(dse::LinearConstraint<double>(dependent, 1), dse::InvalidArgument);
  EXPECT_THROW(dse::LinearConstraint<double>(randomMatrix(5, 4, 12), 1), dse::InvalidArgument);  // 5 exact on 4
  EXPECT_THROW(dse::LinearConstraint<double>(Eigen::MatrixXd(0, 4), 1), dse::InvalidArgument);
  EXPECT_THROW(dse::LinearConstraint<double>(C, 0), dse::InvalidArgument);
  EXPECT_THROW(dse::LinearConstraint<double>(C, 1, Eigen::VectorXd::Zero(2)), dse::InvalidArgument);
  EXPECT_THROW(dse::LinearConstraint<double>(C, 1, Eigen::VectorXd::Constant(3, -1.0)), dse::InvalidArgument);
  Eigen::MatrixXd bad = C;
  bad(1, 1) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(dse::LinearConstraint<double>(bad, 1), dse::InvalidArgument);
  dse::LinearConstraint<double> constraint(C, 2);
  dse::Vector<double> scratch;
  Batch<double> x(2, 5);
  EXPECT_THROW(constraint.project(0, x, scratch), dse::DimensionMismatch);
  Batch<double> three(3, 4);
  EXPECT_THROW(constraint.project(0, three, scratch), dse::DimensionMismatch);
  Batch<double> one(1, 4);
  EXPECT_THROW(constraint.project(2, one, scratch), dse::DimensionMismatch);
}

// The sampler with a constraint: the samples satisfy its exact equations to rounding, for DDPM
// and DDIM; and with a diagonal Gaussian and equations that fix coordinates, the free coordinates
// are the plain sampler's (each coordinate's eps depends on that coordinate alone, and the
// projection moves only the fixed ones).
TEST(SamplerWithConstraint, SamplesSatisfyTheEquationsAndLeaveIndependentCoordinatesAlone) {
  const auto schedule = dse::BetaSchedule::cosine(100);
  const dse::GaussianScoreModel<double> model(schedule, Eigen::Vector4d(1, -2, 0.5, 3),
                                              Eigen::Vector4d(1, 0.5, 2, 0.1));
  const Index B = 200;
  for (const dse::SamplingPlan& plan :
       {dse::makeDdpmPlan(schedule, {.num_inference_steps = 20}),
        dse::makeDdimPlan(schedule, {.num_inference_steps = 10}),
        dse::makeDdimPlan(schedule, {.num_inference_steps = 10, .clip = {.enabled = true, .lower = -4, .upper = 4}})}) {
    const dse::NoiseTape<double> tape(plan, B, 4, 21);
    dse::ThreadPool two(2);
    dse::Sampler<dse::GaussianScoreModel<double>> sampler(plan, {.rows_per_chunk = 16, .pool = &two});
    Batch<double> plain(B, 4), fixed(B, 4), mixed(B, 4);
    sampler.sample(model, tape, Batch<double>(), plain);
    // Coordinates 1 and 3 fixed to per-row targets.
    Eigen::MatrixXd select = Eigen::MatrixXd::Zero(2, 4);
    select(0, 1) = 1.0;
    select(1, 3) = 1.0;
    dse::LinearConstraint<double> fix(select, B);
    fix.targets() = randomMatrix(B, 2, 22);
    sampler.sample(model, tape, Batch<double>(), fix, fixed);
    // To rounding: the constrained step materialises x0, which a compiler may round apart from the
    // plain step's fused expression (Clang's TSan build does; GCC's release build is bit for bit).
    EXPECT_LE((fixed.col(0) - plain.col(0)).cwiseAbs().maxCoeff(), 1e-12);
    EXPECT_LE((fixed.col(2) - plain.col(2)).cwiseAbs().maxCoeff(), 1e-12);
    EXPECT_LE((fixed.col(1) - fix.targets().col(0)).cwiseAbs().maxCoeff(), 1e-12);
    EXPECT_LE((fixed.col(3) - fix.targets().col(1)).cwiseAbs().maxCoeff(), 1e-12);
    // Equations mixing the coordinates hold too, and the same on one thread.
    const Eigen::MatrixXd C = randomMatrix(2, 4, 23);
    dse::LinearConstraint<double> general(C, B);
    general.targets() = randomMatrix(B, 2, 24);
    sampler.sample(model, tape, Batch<double>(), general, mixed);
    EXPECT_LE((mixed * C.transpose() - general.targets()).cwiseAbs().maxCoeff(), 1e-12);
    dse::ThreadPool one(1);
    dse::Sampler<dse::GaussianScoreModel<double>> serial(plan, {.rows_per_chunk = 16, .pool = &one});
    Batch<double> again(B, 4);
    serial.sample(model, tape, Batch<double>(), general, again);
    EXPECT_EQ(again, mixed);
    // In float, to float rounding.
    const dse::GaussianScoreModel<float> model_f(schedule, Eigen::Vector4d(1, -2, 0.5, 3),
                                                 Eigen::Vector4d(1, 0.5, 2, 0.1));
    const dse::NoiseTape<float> tape_f(plan, B, 4, 21);
    dse::LinearConstraint<float> general_f(C, B);
    general_f.targets() = general.targets().cast<float>();
    Batch<float> mixed_f(B, 4);
    dse::Sampler<dse::GaussianScoreModel<float>>(plan).sample(model_f, tape_f, Batch<float>(), general_f, mixed_f);
    EXPECT_LE((mixed_f.cast<double>() * C.transpose() - general.targets()).cwiseAbs().maxCoeff(), 1e-5);
  }
}

TEST(SamplerWithConstraint, RejectsAConstraintOfAnotherShape) {
  const auto schedule = dse::BetaSchedule::cosine(100);
  const dse::GaussianScoreModel<double> model(schedule, Eigen::Vector2d(0, 0), Eigen::Vector2d(1, 1));
  const auto plan = dse::makeDdimPlan(schedule, {.num_inference_steps = 5});
  const dse::NoiseTape<double> tape(plan, 3, 2, 1);
  dse::Sampler<dse::GaussianScoreModel<double>> sampler(plan);
  Batch<double> out(3, 2);
  EXPECT_THROW(
      sampler.sample(model, tape, Batch<double>(), dse::LinearConstraint<double>(randomMatrix(1, 2, 1), 4), out),
      dse::DimensionMismatch);
  EXPECT_THROW(
      sampler.sample(model, tape, Batch<double>(), dse::LinearConstraint<double>(randomMatrix(1, 3, 1), 3), out),
      dse::DimensionMismatch);
}

}  // namespace
