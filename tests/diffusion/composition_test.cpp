#include "dse/diffusion/composition.hpp"

#include <gtest/gtest.h>

#include "random_batch.hpp"

#include <cmath>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>

#include "dse/diffusion/any_score_model.hpp"
#include "dse/diffusion/gaussian_score_model.hpp"
#include "dse/models/diffusion_policy.hpp"
#include "dse/rng.hpp"
#include "dse/testing/score_model_properties.hpp"

namespace {

using dse::Batch;
using dse::BatchRef;
using dse::ConstBatchRef;
using Gaussian = dse::GaussianScoreModel<double>;
using Mixture = dse::GaussianMixtureScoreModel<double>;

const dse::BetaSchedule& cosine() {
  static const auto s = dse::BetaSchedule::cosine(100);
  return s;
}

// eps = scale * a_t: no workspace, no declared T, no VJP.
struct ScaledIdentity {
  using Scalar = double;
  dse::Index dim = 2;
  double scale = 0.5;
  dse::Index actionDim() const { return dim; }
  dse::Index observationDim() const { return 0; }
  void predictNoise(ConstBatchRef<double> a_t, int, ConstBatchRef<double>, BatchRef<double> eps) const {
    eps = scale * a_t;
  }
};

// Fails whenever it is evaluated.
struct Throwing {
  using Scalar = double;
  dse::Index actionDim() const { return 2; }
  dse::Index observationDim() const { return 0; }
  void predictNoise(ConstBatchRef<double>, int, ConstBatchRef<double>, BatchRef<double>) const {
    throw std::runtime_error("Throwing::predictNoise was evaluated");
  }
  void noiseVjp(ConstBatchRef<double>, int, ConstBatchRef<double>, ConstBatchRef<double>, BatchRef<double>) const {
    throw std::runtime_error("Throwing::noiseVjp was evaluated");
  }
};

static_assert(dse::ScoreModel<ScaledIdentity> && !dse::DifferentiableScoreModel<ScaledIdentity>);
static_assert(dse::DifferentiableScoreModel<dse::Composition<Gaussian, Mixture>>);
static_assert(dse::ScoreModel<dse::Composition<Gaussian, ScaledIdentity>>);
static_assert(!dse::DifferentiableScoreModel<dse::Composition<Gaussian, ScaledIdentity>>);
static_assert(dse::DifferentiableScoreModel<dse::DynamicComposition<double>>);

Gaussian gaussianA() { return {cosine(), Eigen::Vector2d(5, 5), Eigen::Vector2d(1, 1)}; }
Gaussian gaussianB() { return {cosine(), Eigen::Vector2d(-5, -5), Eigen::Vector2d(1, 1)}; }
Mixture twoModes() {
  Eigen::MatrixXd means(2, 2), variances(2, 2);
  means << 1.0, -2.0, -1.5, 3.0;
  variances << 0.3, 0.8, 1.2, 0.1;
  return {cosine(), Eigen::Vector2d(0.4, 0.6), means, variances};
}

template <class M>
Batch<double> noiseOf(const M& model, const Batch<double>& x, int t) {
  Batch<double> eps(x.rows(), x.cols());
  dse::WorkspaceOf<M> ws;
  dse::predictNoise(model, x, t, Batch<double>(), eps, ws);
  return eps;
}

template <class M>
Batch<double> vjpOf(const M& model, const Batch<double>& x, int t, const Batch<double>& v) {
  Batch<double> grad(x.rows(), x.cols());
  dse::WorkspaceOf<M> ws;
  dse::noiseVjp(model, x, t, Batch<double>(), v, grad, ws);
  return grad;
}

TEST(Composition, IsTheWeightedSumOfItsMembers) {
  const Eigen::Vector3d w(0.2, 0.5, 0.3);
  const dse::Composition fixed(w, gaussianA(), gaussianB(), twoModes());
  const dse::DynamicComposition<double> dynamic({gaussianA(), gaussianB(), twoModes()}, w);
  const Batch<double> x = dse::test::randomBatch(9, 2, 1, 3.0), v = dse::test::randomBatch(9, 2, 2);
  for (const int t : {0, 33, 99}) {
    const Batch<double> expected =
        0.2 * noiseOf(gaussianA(), x, t) + 0.5 * noiseOf(gaussianB(), x, t) + 0.3 * noiseOf(twoModes(), x, t);
    EXPECT_TRUE(noiseOf(fixed, x, t).isApprox(expected, 1e-14));
    EXPECT_TRUE(noiseOf(dynamic, x, t).isApprox(expected, 1e-14));
    const Batch<double> expected_vjp =
        0.2 * vjpOf(gaussianA(), x, t, v) + 0.5 * vjpOf(gaussianB(), x, t, v) + 0.3 * vjpOf(twoModes(), x, t, v);
    EXPECT_TRUE(vjpOf(fixed, x, t, v).isApprox(expected_vjp, 1e-14));
    EXPECT_TRUE(vjpOf(dynamic, x, t, v).isApprox(expected_vjp, 1e-14));
  }
  EXPECT_EQ(fixed.numMembers(), 3);
  EXPECT_EQ(dynamic.numMembers(), 3);
  EXPECT_EQ(fixed.numTrainSteps(), 100);
  EXPECT_EQ(dynamic.numTrainSteps(), 100);
  EXPECT_EQ(fixed.weights(), w);
}

TEST(Composition, UnitWeightReproducesTheMemberBitForBit) {
  const Batch<double> x = dse::test::randomBatch(7, 2, 3, 3.0), v = dse::test::randomBatch(7, 2, 4);
  for (int i = 0; i < 3; ++i) {
    const Eigen::Vector3d e = Eigen::Vector3d::Unit(i);
    const dse::Composition fixed(e, gaussianA(), gaussianB(), twoModes());
    const dse::DynamicComposition<double> dynamic({gaussianA(), gaussianB(), twoModes()}, e);
    for (const int t : {0, 50, 99}) {
      const Batch<double> member = i == 0   ? noiseOf(gaussianA(), x, t)
                                   : i == 1 ? noiseOf(gaussianB(), x, t)
                                            : noiseOf(twoModes(), x, t);
      EXPECT_EQ(noiseOf(fixed, x, t), member);
      EXPECT_EQ(noiseOf(dynamic, x, t), member);
      const Batch<double> member_vjp = i == 0   ? vjpOf(gaussianA(), x, t, v)
                                       : i == 1 ? vjpOf(gaussianB(), x, t, v)
                                                : vjpOf(twoModes(), x, t, v);
      EXPECT_EQ(vjpOf(fixed, x, t, v), member_vjp);
      EXPECT_EQ(vjpOf(dynamic, x, t, v), member_vjp);
    }
  }
}

TEST(Composition, MembersOfWeightZeroAreNotEvaluated) {
  const Batch<double> x = dse::test::randomBatch(4, 2, 5), v = dse::test::randomBatch(4, 2, 6);
  dse::Composition fixed(Eigen::Vector2d(1.0, 0.0), gaussianA(), Throwing{});
  EXPECT_EQ(noiseOf(fixed, x, 10), noiseOf(gaussianA(), x, 10));
  EXPECT_EQ(vjpOf(fixed, x, 10, v), vjpOf(gaussianA(), x, 10, v));
  fixed.setWeights(Eigen::Vector2d(0.5, 0.5));
  EXPECT_THROW(noiseOf(fixed, x, 10), std::runtime_error);
  dse::DynamicComposition<double> dynamic({Throwing{}, gaussianA()}, Eigen::Vector2d(0.0, 1.0));
  EXPECT_EQ(noiseOf(dynamic, x, 10), noiseOf(gaussianA(), x, 10));
  EXPECT_EQ(vjpOf(dynamic, x, 10, v), vjpOf(gaussianA(), x, 10, v));
}

TEST(Composition, MemberAccessForTheWeightSearch) {
  const Eigen::Vector3d w(0.6, 0.4, 0.0);
  const dse::Composition fixed(w, gaussianA(), gaussianB(), twoModes());
  const dse::DynamicComposition<double> dynamic({gaussianA(), gaussianB(), twoModes()}, w);
  const Batch<double> x = dse::test::randomBatch(5, 2, 7, 2.0), v = dse::test::randomBatch(5, 2, 8);
  decltype(fixed)::Workspace fws;
  dse::DynamicComposition<double>::Workspace dws;
  Batch<double> eps(5, 2);
  for (int i = 0; i < 3; ++i) {
    const Batch<double> member = i == 0   ? noiseOf(gaussianA(), x, 20)
                                 : i == 1 ? noiseOf(gaussianB(), x, 20)
                                          : noiseOf(twoModes(), x, 20);
    fixed.predictMemberNoise(i, x, 20, Batch<double>(), eps, fws);
    EXPECT_EQ(eps, member);  // also member 2, whose weight is 0
    dynamic.predictMemberNoise(i, x, 20, Batch<double>(), eps, dws);
    EXPECT_EQ(eps, member);
    const Batch<double> member_vjp = i == 0   ? vjpOf(gaussianA(), x, 20, v)
                                     : i == 1 ? vjpOf(gaussianB(), x, 20, v)
                                              : vjpOf(twoModes(), x, 20, v);
    fixed.memberNoiseVjp(i, x, 20, Batch<double>(), v, eps, fws);
    EXPECT_EQ(eps, member_vjp);
    dynamic.memberNoiseVjp(i, x, 20, Batch<double>(), v, eps, dws);
    EXPECT_EQ(eps, member_vjp);
  }
  EXPECT_THROW(fixed.predictMemberNoise(3, x, 20, Batch<double>(), eps, fws), dse::InvalidArgument);
  EXPECT_THROW(dynamic.predictMemberNoise(-1, x, 20, Batch<double>(), eps, dws), dse::InvalidArgument);
  EXPECT_EQ(fixed.member<1>().mean(), gaussianB().mean());
  EXPECT_NE(dynamic.member(2).target<Mixture>(), nullptr);
}

// Composition(w, Composition(u, a, b), c) is Composition((w0 u0, w0 u1, w1), a, b, c).
TEST(Composition, NestsAsAFlatComposition) {
  const dse::Composition inner(Eigen::Vector2d(0.25, 0.75), gaussianA(), gaussianB());
  const dse::Composition nested(Eigen::Vector2d(0.4, 0.6), inner, twoModes());
  const dse::Composition flat(Eigen::Vector3d(0.1, 0.3, 0.6), gaussianA(), gaussianB(), twoModes());
  const Batch<double> x = dse::test::randomBatch(6, 2, 9, 2.0);
  for (const int t : {0, 60, 99}) EXPECT_TRUE(noiseOf(nested, x, t).isApprox(noiseOf(flat, x, t), 1e-14));
}

TEST(Composition, SatisfiesTheScoreModelProperties) {
  const dse::Composition fixed(Eigen::Vector3d(0.2, 0.5, 0.3), gaussianA(), gaussianB(), twoModes());
  const dse::DynamicComposition<double> dynamic({gaussianA(), twoModes(), gaussianB()}, Eigen::Vector3d(0.3, 0.3, 0.4));
  EXPECT_TRUE(dse::testing::scoreModelPropertiesHold(fixed, {.input_scale = 3.0}));
  EXPECT_TRUE(dse::testing::scoreModelPropertiesHold(dynamic, {.input_scale = 3.0, .steps = {0, 10, 50, 90, 99}}));
  // With a member that has no VJP, the type-erased composition still has the other properties.
  const dse::DynamicComposition<double> partial({gaussianA(), ScaledIdentity{}}, Eigen::Vector2d(0.5, 0.5));
  EXPECT_FALSE(partial.isDifferentiable());
  EXPECT_TRUE(dse::testing::scoreModelPropertiesHold(partial));
}

TEST(Composition, RejectsWeightsOffTheSimplex) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const auto expectInvalid = [](const Eigen::VectorXd& w, const char* fragment) {
    try {
      const dse::Composition c(w, gaussianA(), gaussianB());
      ADD_FAILURE() << "no exception for " << fragment;
    } catch (const dse::InvalidArgument& e) {
      EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
    }
    EXPECT_THROW(dse::DynamicComposition<double>({gaussianA(), gaussianB()}, w), dse::InvalidArgument);
  };
  expectInvalid(Eigen::Vector2d(1.5, -0.5), "weights (1.5, -0.5): weight[1] = -0.5 is not a finite number >= 0");
  expectInvalid(Eigen::Vector2d(nan, 1.0), "weight[0] = nan");
  expectInvalid(Eigen::Vector2d(0.5, 0.6), "sum to 1.1");
  expectInvalid(Eigen::Vector2d(0.5, 0.5 + 2 * dse::kSimplexTolerance), "not 1");
  EXPECT_NO_THROW(dse::Composition(Eigen::Vector2d(0.5, 0.5 + 0.5 * dse::kSimplexTolerance), gaussianA(), gaussianB()));
  EXPECT_THROW(dse::Composition(Eigen::Vector3d(0.2, 0.3, 0.5), gaussianA(), gaussianB()), dse::DimensionMismatch);
  EXPECT_THROW(dse::DynamicComposition<double>({gaussianA()}, Eigen::Vector2d(0.5, 0.5)), dse::DimensionMismatch);
  dse::Composition c(Eigen::Vector2d(0.5, 0.5), gaussianA(), gaussianB());
  EXPECT_THROW(c.setWeights(Eigen::Vector2d(-1.0, 2.0)), dse::InvalidArgument);
  EXPECT_EQ(c.weights(), Eigen::Vector2d(0.5, 0.5));  // unchanged on error
}

TEST(Composition, RejectsMembersThatDisagree) {
  const Gaussian three(cosine(), Eigen::Vector3d::Zero(), Eigen::Vector3d::Ones());
  const Gaussian observing(cosine(), Eigen::Vector2d::Zero(), Eigen::Vector2d::Ones(), 4);
  const Gaussian other_t(dse::BetaSchedule::cosine(50), Eigen::Vector2d::Zero(), Eigen::Vector2d::Ones());
  const Eigen::Vector2d w(0.5, 0.5);
  EXPECT_THROW(dse::Composition(w, gaussianA(), three), dse::DimensionMismatch);
  EXPECT_THROW(dse::Composition(w, gaussianA(), observing), dse::DimensionMismatch);
  EXPECT_THROW(dse::Composition(w, gaussianA(), other_t), dse::InvalidArgument);
  EXPECT_THROW(dse::DynamicComposition<double>({gaussianA(), three}, w), dse::DimensionMismatch);
  EXPECT_THROW(dse::DynamicComposition<double>({gaussianA(), other_t}, w), dse::InvalidArgument);
  EXPECT_THROW(dse::DynamicComposition<double>({}, Eigen::VectorXd()), dse::InvalidArgument);
  try {
    dse::Composition(w, gaussianA(), three);
  } catch (const dse::DimensionMismatch& e) {
    EXPECT_NE(std::string(e.what()).find("member 1 has actionDim 3"), std::string::npos) << e.what();
  }
  // A member that declares no T takes the others'.
  const dse::Composition mixed(w, ScaledIdentity{}, gaussianA());
  EXPECT_EQ(mixed.numTrainSteps(), 100);
  const dse::Composition unknown(w, ScaledIdentity{}, ScaledIdentity{});
  EXPECT_EQ(unknown.numTrainSteps(), 0);
  // Calls are checked.
  Batch<double> eps(3, 2);
  decltype(mixed)::Workspace ws;
  EXPECT_THROW(mixed.predictNoise(Batch<double>(3, 3), 0, Batch<double>(), eps, ws), dse::DimensionMismatch);
  EXPECT_THROW(mixed.predictNoise(Batch<double>::Zero(3, 2), 100, Batch<double>(), eps, ws), dse::InvalidArgument);
}

// Policies over one 2-joint waypoint, normalised by `normalizer`.
dse::DiffusionPolicy<Gaussian> policyOf(const Gaussian& model, const dse::Normalizer& normalizer) {
  return {model, cosine(), normalizer, 1, 2};
}

TEST(Composition, RequiresOneNormaliser) {
  const dse::Normalizer unit = dse::Normalizer::identity(2);
  const dse::Normalizer minmax(dse::Normalizer::Kind::kMinMax, Eigen::Vector2d(0.1, -0.2), Eigen::Vector2d(1.5, 2.0));
  const dse::Normalizer nudged(dse::Normalizer::Kind::kMinMax, Eigen::Vector2d(0.1, -0.2),
                               Eigen::Vector2d(1.5, std::nextafter(2.0, 3.0)));  // one ulp off
  const Eigen::Vector3d w(0.5, 0.25, 0.25);
  const auto a = policyOf(gaussianA(), minmax), b = policyOf(gaussianB(), minmax);

  // Same normaliser (a bare model declares none and is free to join): the composition declares it.
  const dse::Composition same(w, a, b, gaussianA());
  ASSERT_NE(same.declaredNormalizer(), nullptr);
  EXPECT_EQ(*same.declaredNormalizer(), minmax);
  const dse::Composition copy = same;  // looked up in the copy's own members
  EXPECT_EQ(copy.declaredNormalizer(), &copy.member<0>().normalizer());
  const dse::DynamicComposition<double> dynamic({gaussianA(), a, b}, w);
  ASSERT_NE(dynamic.declaredNormalizer(), nullptr);
  EXPECT_EQ(*dynamic.declaredNormalizer(), minmax);
  const dse::AnyScoreModel<double> any(a);
  EXPECT_EQ(dse::declaredNormalizer(any), &any.target<dse::DiffusionPolicy<Gaussian>>()->normalizer());
  EXPECT_EQ(dse::declaredNormalizer(gaussianA()), nullptr);
  EXPECT_EQ(dse::Composition(Eigen::Vector2d(0.5, 0.5), gaussianA(), gaussianB()).declaredNormalizer(), nullptr);
  // A composition of policies is itself a member that declares the normaliser.
  const dse::DynamicComposition<double> nested({dse::AnyScoreModel<double>(same), gaussianB()},
                                               Eigen::Vector2d(0.5, 0.5));
  EXPECT_EQ(*nested.declaredNormalizer(), minmax);

  // Any difference, down to one ulp of one scale, or the kind, is an error naming both members.
  const auto c = policyOf(gaussianB(), nudged), d = policyOf(gaussianB(), unit);
  EXPECT_THROW(dse::Composition(w, a, gaussianA(), c), dse::InvalidArgument);
  EXPECT_THROW(dse::DynamicComposition<double>({a, gaussianA(), d}, w), dse::InvalidArgument);
  EXPECT_THROW(dse::DynamicComposition<double>({dse::AnyScoreModel<double>(same), d}, Eigen::Vector2d(0.5, 0.5)),
               dse::InvalidArgument);
  try {
    dse::DynamicComposition<double>({a, gaussianA(), c}, w);
    ADD_FAILURE() << "no error";
  } catch (const dse::InvalidArgument& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("member 0 and member 2"), std::string::npos) << what;
    EXPECT_NE(what.find("normalisers differ"), std::string::npos) << what;
  }
}

TEST(AnyScoreModel, ForwardsToTheWrappedModel) {
  const auto shared = std::make_shared<const Mixture>(twoModes());
  const dse::AnyScoreModel<double> by_pointer(shared);
  EXPECT_EQ(shared.use_count(), 2);
  const dse::AnyScoreModel<double> copy = by_pointer;  // shares, does not copy the model
  EXPECT_EQ(shared.use_count(), 2);
  EXPECT_EQ(copy.target<Mixture>(), shared.get());
  EXPECT_EQ(copy.target<Gaussian>(), nullptr);
  const dse::AnyScoreModel<double> by_value(gaussianA());
  EXPECT_TRUE(by_value.isDifferentiable());
  EXPECT_EQ(by_value.numTrainSteps(), 100);
  EXPECT_EQ(by_value.actionDim(), 2);
  const Batch<double> x = dse::test::randomBatch(6, 2, 10, 2.0), v = dse::test::randomBatch(6, 2, 11);
  EXPECT_EQ(noiseOf(by_pointer, x, 42), noiseOf(*shared, x, 42));
  EXPECT_EQ(vjpOf(by_pointer, x, 42, v), vjpOf(*shared, x, 42, v));
  EXPECT_EQ(noiseOf(by_value, x, 42), noiseOf(gaussianA(), x, 42));
  const auto mutable_model = std::make_shared<Gaussian>(gaussianB());
  const dse::AnyScoreModel<double> from_mutable(mutable_model);
  EXPECT_EQ(from_mutable.target<Gaussian>(), mutable_model.get());
  EXPECT_EQ(noiseOf(from_mutable, x, 42), noiseOf(gaussianB(), x, 42));
  // One workspace used with models of different workspace types is re-created, not misused.
  dse::AnyScoreModel<double>::Workspace ws;
  Batch<double> eps(6, 2);
  by_pointer.predictNoise(x, 3, Batch<double>(), eps, ws);
  by_value.predictNoise(x, 3, Batch<double>(), eps, ws);
  EXPECT_EQ(eps, noiseOf(gaussianA(), x, 3));
  by_pointer.predictNoise(x, 3, Batch<double>(), eps, ws);
  EXPECT_EQ(eps, noiseOf(*shared, x, 3));
  EXPECT_TRUE(dse::testing::scoreModelPropertiesHold(by_pointer));
}

TEST(AnyScoreModel, ReportsAMissingVjp) {
  const dse::AnyScoreModel<double> model(ScaledIdentity{});
  EXPECT_FALSE(model.isDifferentiable());
  EXPECT_EQ(model.numTrainSteps(), 0);
  const Batch<double> x = dse::test::randomBatch(3, 2, 12);
  EXPECT_EQ(noiseOf(model, x, 7), 0.5 * x);
  Batch<double> grad(3, 2);
  dse::AnyScoreModel<double>::Workspace ws;
  EXPECT_THROW(model.noiseVjp(x, 7, Batch<double>(), x, grad, ws), dse::InvalidArgument);
  const dse::DynamicComposition<double> composition({model, gaussianA()}, Eigen::Vector2d(0.5, 0.5));
  dse::DynamicComposition<double>::Workspace cws;
  EXPECT_THROW(composition.noiseVjp(x, 7, Batch<double>(), x, grad, cws), dse::InvalidArgument);
  EXPECT_THROW(composition.memberNoiseVjp(0, x, 7, Batch<double>(), x, grad, cws), dse::InvalidArgument);
  EXPECT_NO_THROW(composition.memberNoiseVjp(1, x, 7, Batch<double>(), x, grad, cws));
  EXPECT_THROW(dse::AnyScoreModel<double>(std::shared_ptr<const Gaussian>()), dse::InvalidArgument);
}

}  // namespace
