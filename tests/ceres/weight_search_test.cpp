// The compositional-weight search end to end on analytic models: exact gradients through the
// sampler against central differences, recovery of a known composition, the numeric fallback,
// and errors that cross Ceres.
#include "dse/ceres/weight_search.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <stdexcept>

#include "dse/diffusion/composition.hpp"
#include "dse/diffusion/gaussian_score_model.hpp"
#include "dse/diffusion/sampler.hpp"
#include "dse/kinematics/serial_chain.hpp"
#include "dse/mmd/median_heuristic.hpp"
#include "dse/mmd/rational_quadratic_kernel.hpp"
#include "dse/models/diffusion_policy.hpp"
#include "dse/rng.hpp"
#include "dse/search/composed_mmd_objective.hpp"

namespace {

using Kernel = dse::RationalQuadraticKernel<double>;
using Objective = dse::ComposedMmdObjective<double, dse::SerialChain<double>, Kernel>;

// A Cartesian robot: three prismatic joints along x, y, z, so a 3-D action is a tip position.
dse::SerialChain<double> cartesianChain() {
  std::vector<dse::JointSpec> joints(3);
  const char* names[] = {"x", "y", "z"};
  for (int i = 0; i < 3; ++i) {
    joints[i].name = names[i];
    joints[i].type = dse::JointType::kPrismatic;
    joints[i].child_link = std::string("link_") + names[i];
    joints[i].axis = Eigen::Vector3d::Unit(i);
    joints[i].lower = -10.0;
    joints[i].upper = 10.0;
  }
  return dse::SerialChain<double>::fromJoints("base", joints);
}

// Four Gaussians N(mu_i, 0.05^2 I) with affinely independent means: a composition with weights w
// is N(sum w_i mu_i, 0.05^2 I), so w is identifiable from samples.
std::vector<dse::AnyScoreModel<double>> gaussians(const dse::BetaSchedule& schedule, double std = 0.05) {
  const Eigen::Vector3d means[] = {{0.4, 0, 0}, {0, 0.4, 0}, {0, 0, 0.4}, {0, 0, 0}};
  std::vector<dse::AnyScoreModel<double>> members;
  for (const auto& mu : means)
    members.emplace_back(dse::GaussianScoreModel<double>(schedule, mu, Eigen::Vector3d::Constant(std * std)));
  return members;
}

struct Fixture {
  dse::BetaSchedule schedule = dse::BetaSchedule::cosine(100);
  dse::SamplingPlan plan = dse::makeDdimPlan(schedule, {.num_inference_steps = 25});
  dse::SerialChain<double> chain = cartesianChain();
  std::vector<dse::AnyScoreModel<double>> members = gaussians(schedule);

  // `count` samples of the composition with weights w, drawn by the plain sampler with `seed`.
  dse::Batch<double> composedSamples(const Eigen::VectorXd& w, dse::Index count, std::uint64_t seed) const {
    std::vector<dse::DynamicComposition<double>::Member> list(members.begin(), members.end());
    dse::DynamicComposition<double> composition(list, w);
    dse::NoiseTape<double> tape(plan, count, 3, seed);
    dse::Batch<double> out(count, 3), obs(count, 0);
    dse::Sampler<dse::DynamicComposition<double>> sampler(plan);
    sampler.sample(composition, tape, obs, out);
    return out;
  }

  Objective objective(const dse::Batch<double>& demos, dse::Index samples, std::uint64_t seed,
                      std::vector<dse::AnyScoreModel<double>> list) const {
    const dse::FkFeatures demo_features = dse::computeFkFeatures(chain, demos, 1);
    const double gamma = dse::medianHeuristicGamma(demo_features);
    dse::FkKernel<Kernel> kernel(Kernel(gamma), demo_features);
    dse::ComposedSamplingSetup<double> setup;
    setup.members = std::move(list);
    setup.plan = plan;
    setup.normalizer = dse::Normalizer::identity(3);
    setup.horizon = 1;
    setup.observations.resize(samples, 0);
    setup.seed = seed;
    return Objective(std::move(setup), chain, dse::MmdFkObjective<Kernel>(kernel, demo_features.positions));
  }
};

TEST(ComposedMmdObjective, ExactGradientMatchesCentralDifferences) {
  Fixture fx;
  const Eigen::VectorXd w_true = (Eigen::VectorXd(4) << 0.6, 0.3, 0.1, 0.0).finished();
  Objective f = fx.objective(fx.composedSamples(w_true, 60, 7), 50, 11, fx.members);
  ASSERT_TRUE(f.hasExactGradient());
  for (const Eigen::Vector4d& w : {Eigen::Vector4d(0.25, 0.25, 0.25, 0.25), Eigen::Vector4d(0.5, 0.1, 0.2, 0.2),
                                   Eigen::Vector4d(0.6, 0.3, 0.1, 0.0)}) {
    Eigen::VectorXd exact, numeric;
    const double value = f.valueAndGradient(w, exact);
    const double same = dse::centralDifferenceGradient(f, w, numeric, 1e-5);
    EXPECT_EQ(value, same);  // common random numbers: f is a deterministic function of w
    EXPECT_LT((exact - numeric).norm(), 1e-5 * exact.norm())
        << "exact " << exact.transpose() << "\nnumeric " << numeric.transpose();
  }
}

// Members in a temporal basis: the objective decodes their coefficients before the FK, and the
// exact gradient goes back through the basis' transpose (and its standardisation).
TEST(ComposedMmdObjective, ExactGradientThroughATemporalBasisMatchesCentralDifferences) {
  Fixture fx;
  constexpr dse::Index kHorizon = 8, kK = 4, kDof = 3;
  dse::Batch<double> spread(30, kHorizon * kDof);
  dse::Rng rng(5);
  for (dse::Index i = 0; i < spread.size(); ++i) spread.data()[i] = 0.3 * rng.normal();
  for (const dse::TemporalBasis& basis :
       {dse::TemporalBasis::dct(kHorizon, kK),
        dse::TemporalBasis::bspline(kHorizon, kK).standardizedOn(dse::Normalizer::Kind::kGaussian, spread)}) {
    SCOPED_TRACE(basis.describe());
    std::vector<dse::AnyScoreModel<double>> members;
    for (int i = 0; i < 3; ++i) {
      Eigen::VectorXd mu(kK * kDof);
      for (dse::Index c = 0; c < mu.size(); ++c) mu[c] = 0.5 * std::sin(1.0 + i + 0.7 * static_cast<double>(c));
      members.emplace_back(
          dse::GaussianScoreModel<double>(fx.schedule, mu, Eigen::VectorXd::Constant(kK * kDof, 0.01)));
    }
    dse::Batch<double> demos(12, kHorizon * kDof);
    for (dse::Index i = 0; i < demos.size(); ++i) demos.data()[i] = 0.2 * rng.normal();
    const dse::FkFeatures demo_features = dse::computeFkFeatures(fx.chain, demos, kHorizon);
    dse::FkKernel<Kernel> kernel(Kernel(dse::medianHeuristicGamma(demo_features)), demo_features);
    dse::ComposedSamplingSetup<double> setup;
    setup.members = members;
    setup.plan = fx.plan;
    setup.normalizer = dse::Normalizer::identity(kDof);
    setup.horizon = kHorizon;
    setup.basis = basis;
    setup.observations.resize(20, 0);
    setup.seed = 3;
    Objective f(std::move(setup), fx.chain, dse::MmdFkObjective<Kernel>(kernel, demo_features.positions));
    const Eigen::Vector3d w(0.5, 0.3, 0.2);
    Eigen::VectorXd exact, numeric;
    f.valueAndGradient(w, exact);
    dse::centralDifferenceGradient(f, w, numeric, 1e-5);
    EXPECT_LT((exact - numeric).norm(), 1e-5 * exact.norm())
        << "exact " << exact.transpose() << "\nnumeric " << numeric.transpose();
    // The samples it reports are decoded trajectories: horizon x dof columns.
    EXPECT_EQ(f.lastSamples().cols(), kHorizon * kDof);
  }
}

TEST(ComposedMmdObjective, RequiresTheMembersNormaliser) {
  Fixture fx;
  const dse::Batch<double> demos = fx.composedSamples(Eigen::VectorXd::Constant(4, 0.25), 20, 3);
  const auto policy = [&](const dse::Normalizer& n) -> dse::AnyScoreModel<double> {
    return dse::DiffusionPolicy<dse::GaussianScoreModel<double>>(
        *fx.members[0].target<dse::GaussianScoreModel<double>>(), fx.schedule, n, 1, 3);
  };
  const dse::Normalizer scaled(dse::Normalizer::Kind::kGaussian, Eigen::Vector3d::Zero(), Eigen::Vector3d::Constant(2));
  // The setup denormalises with the identity: a member declaring it is fine, one trained on
  // another normaliser is an error naming it.
  EXPECT_NO_THROW(fx.objective(demos, 10, 1, {fx.members[1], policy(dse::Normalizer::identity(3))}));
  try {
    fx.objective(demos, 10, 1, {fx.members[1], policy(scaled)});
    ADD_FAILURE() << "no error";
  } catch (const dse::InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("member 1: normalisers differ"), std::string::npos) << e.what();
  }
}

TEST(ComposedMmdObjective, ValueIsDeterministicAndIndependentOfThreads) {
  Fixture fx;
  const Eigen::Vector4d w(0.4, 0.3, 0.2, 0.1);
  const dse::Batch<double> demos = fx.composedSamples(w, 30, 3);
  dse::ThreadPool one(1), three(3);
  Objective a = fx.objective(demos, 40, 5, fx.members), b = fx.objective(demos, 40, 5, fx.members);
  a.setPool(&one);
  b.setPool(&three);
  // The set pool runs the whole evaluation, FK and MMD included: the default pool runs nothing.
  const std::uint64_t default_before = dse::defaultThreadPool().numDispatches();
  Eigen::VectorXd ga, gb;
  const double fa = a.valueAndGradient(w, ga), fb = b.valueAndGradient(w, gb);
  EXPECT_EQ(fa, fb);
  EXPECT_TRUE(ga == gb);
  EXPECT_EQ(a.value(w), b.value(w));
  EXPECT_EQ(a.value(w), fa);  // a value after a gradient: the same sampling
  EXPECT_EQ(dse::defaultThreadPool().numDispatches(), default_before);
  EXPECT_GT(three.numDispatches(), 0u);
  // The comparisons can fail: another seed or other weights give other values.
  Objective c = fx.objective(demos, 40, 6, fx.members);
  EXPECT_NE(c.value(w), fa);
  EXPECT_NE(a.value(Eigen::Vector4d(0.1, 0.2, 0.3, 0.4)), fa);
}

TEST(ComposedMmdObjective, SamplesOfAWeightVectorAreThoseOfTheSamplerBitForBit) {
  // The objective samples through dse::Sampler: its samples are the Sampler's on a
  // DynamicComposition, to the bit, with and without the gradient's trace (which evaluates every
  // member and sums the composition itself) and with a member at weight 0.
  Fixture fx;
  dse::ThreadPool three(3);
  for (const Eigen::Vector4d& w : {Eigen::Vector4d(0.2, 0.3, 0.5, 0.0), Eigen::Vector4d(0.1, 0.2, 0.3, 0.4),
                                   Eigen::Vector4d(0.0, 1.0, 0.0, 0.0)}) {
    Objective f = fx.objective(fx.composedSamples(w, 20, 1), 70, 99, fx.members);
    const dse::Batch<double> expected = fx.composedSamples(w, 70, 99);
    f.value(w);
    EXPECT_TRUE(f.lastSamples() == expected) << w.transpose();
    Eigen::VectorXd gradient;
    f.setPool(&three);
    f.valueAndGradient(w, gradient);
    EXPECT_TRUE(f.lastSamples() == expected) << w.transpose();
    // The comparison can fail: another seed samples other points.
    EXPECT_FALSE(fx.composedSamples(w, 70, 98) == expected);
  }
}

TEST(ComposedMmdObjective, IsDefinedOffTheSimplex) {
  // Central differences probe w +- h e_i, off the simplex; w = 0 composes to eps = 0.
  Fixture fx;
  Objective f = fx.objective(fx.composedSamples(Eigen::Vector4d(0.25, 0.25, 0.25, 0.25), 20, 1), 10, 4, fx.members);
  EXPECT_TRUE(std::isfinite(f.value(Eigen::Vector4d(0.7, 0.7, -0.2, 0.0))));
  EXPECT_TRUE(std::isfinite(f.value(Eigen::Vector4d::Zero())));
  EXPECT_THROW(f.value(Eigen::Vector4d(0.5, NAN, 0.5, 0.0)), dse::InvalidArgument);
  EXPECT_THROW(f.value(Eigen::Vector3d(0.5, 0.5, 0.0)), dse::DimensionMismatch);
}

TEST(WeightSearch, RecoversAKnownComposition) {
  Fixture fx;
  const Eigen::VectorXd w_true = (Eigen::VectorXd(4) << 0.6, 0.3, 0.1, 0.0).finished();
  Objective f = fx.objective(fx.composedSamples(w_true, 400, 2024), 400, 77, fx.members);
  dse::WeightSearchOptions options;
  options.seed = 1;
  const dse::WeightSearchResult result = dse::searchWeights(f, options);
  EXPECT_TRUE(result.exact_gradient);
  EXPECT_EQ(result.starts.size(), 4u);
  EXPECT_LT((result.weights - w_true).cwiseAbs().maxCoeff(), 0.03) << result.weights.transpose();
  EXPECT_DOUBLE_EQ(result.weights.sum(), 1.0);
  EXPECT_GE(result.weights.minCoeff(), 0.0);
  for (const auto& start : result.starts) {
    EXPECT_LE(start.cost, start.initial_cost);
    EXPECT_FALSE(start.history.empty());
  }
  EXPECT_GT(result.evaluations, 0);
}

TEST(WeightSearch, CentralDifferenceFallbackReachesTheSameOptimum) {
  Fixture fx;
  const Eigen::VectorXd w_true = (Eigen::VectorXd(4) << 0.2, 0.5, 0.0, 0.3).finished();
  Objective f = fx.objective(fx.composedSamples(w_true, 200, 8), 200, 9, fx.members);
  dse::WeightSearchOptions options;
  options.starts = 2;
  const auto exact = dse::searchWeights(f, options);
  options.gradient = dse::WeightGradient::kCentralDifference;
  const auto numeric = dse::searchWeights(f, options);
  EXPECT_FALSE(numeric.exact_gradient);
  EXPECT_LT((exact.weights - numeric.weights).cwiseAbs().maxCoeff(), 5e-3)
      << exact.weights.transpose() << " vs " << numeric.weights.transpose();
  EXPECT_LT((exact.weights - w_true).cwiseAbs().maxCoeff(), 0.03);
  // The fallback pays 2(N+1) evaluations per gradient.
  EXPECT_GT(numeric.evaluations, 3 * exact.evaluations);
}

TEST(WeightSearch, VanillaCompositionUsesOnlyTheBaseMembers) {
  // The same function with fewer members: weights over the first three Gaussians only.
  Fixture fx;
  const Eigen::VectorXd w_true = (Eigen::VectorXd(4) << 0.5, 0.5, 0.0, 0.0).finished();
  std::vector<dse::AnyScoreModel<double>> base(fx.members.begin(), fx.members.begin() + 3);
  Objective f = fx.objective(fx.composedSamples(w_true, 200, 4), 200, 5, base);
  dse::WeightSearchOptions options;
  options.starts = 2;
  const auto result = dse::searchWeights(f, options);
  ASSERT_EQ(result.weights.size(), 3);
  EXPECT_LT((result.weights - Eigen::Vector3d(0.5, 0.5, 0.0)).cwiseAbs().maxCoeff(), 0.03);
}

// A model that throws at a given step: the exception must surface from searchWeights, not abort
// inside Ceres.
struct ThrowingModel {
  using Scalar = double;
  dse::Index actionDim() const { return 3; }
  dse::Index observationDim() const { return 0; }
  void predictNoise(dse::ConstBatchRef<double>, int t, dse::ConstBatchRef<double>, dse::BatchRef<double> eps) const {
    if (t < 50) throw dse::NumericalError("ThrowingModel: refusing step < 50");
    eps.setZero();
  }
};

TEST(WeightSearch, ObjectiveErrorsCrossCeresAsExceptions) {
  Fixture fx;
  auto list = fx.members;
  list.push_back(ThrowingModel{});
  Objective f = fx.objective(fx.composedSamples(Eigen::Vector4d(0.25, 0.25, 0.25, 0.25), 20, 1), 20, 2, list);
  EXPECT_FALSE(f.hasExactGradient());
  dse::WeightSearchOptions options;
  options.initial_weights = {Eigen::VectorXd::Constant(5, 0.2)};
  options.starts = 1;
  EXPECT_THROW(dse::searchWeights(f, options), dse::NumericalError);
  options.gradient = dse::WeightGradient::kExact;
  EXPECT_THROW(dse::searchWeights(f, options), dse::InvalidArgument);
}

TEST(WeightSearch, RejectsBadOptionsAndWeights) {
  Fixture fx;
  Objective f = fx.objective(fx.composedSamples(Eigen::Vector4d(0.25, 0.25, 0.25, 0.25), 20, 1), 20, 2, fx.members);
  dse::WeightSearchOptions options;
  options.starts = 0;
  EXPECT_THROW(dse::searchWeights(f, options), dse::InvalidArgument);
  options.starts = 1;
  options.initial_weights = {Eigen::Vector4d(0.5, 0.5, 0.5, -0.5)};
  EXPECT_THROW(dse::searchWeights(f, options), dse::InvalidArgument);
  EXPECT_THROW(f.value(Eigen::Vector3d(0.3, 0.3, 0.4)), dse::DimensionMismatch);
  EXPECT_THROW(f.value(Eigen::Vector4d(NAN, 0.3, 0.3, 0.4)), dse::InvalidArgument);
}

}  // namespace
