// dse/testing/weight_objective_properties.hpp on dse's objectives (ComposedMmdObjective through
// the sampler, MeanObjective), and each check failing on an objective broken on purpose.
#include "dse/testing/weight_objective_properties.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "dse/diffusion/gaussian_score_model.hpp"
#include "dse/kinematics/serial_chain.hpp"
#include "dse/mmd/median_heuristic.hpp"
#include "dse/mmd/rational_quadratic_kernel.hpp"
#include "dse/rng.hpp"
#include "dse/search/composed_mmd_objective.hpp"
#include "dse/search/mean_objective.hpp"

namespace {

using Kernel = dse::RationalQuadraticKernel<double>;

// A Cartesian robot (three prismatic joints): the objective keeps a reference to it.
const dse::SerialChain<double>& cartesianChain() {
  static const dse::SerialChain<double> chain = [] {
    std::vector<dse::JointSpec> joints(3);
    for (int i = 0; i < 3; ++i) {
      joints[i].name = std::string(1, static_cast<char>('x' + i));
      joints[i].type = dse::JointType::kPrismatic;
      joints[i].child_link = "link_" + joints[i].name;
      joints[i].axis = Eigen::Vector3d::Unit(i);
      joints[i].lower = -10.0;
      joints[i].upper = 10.0;
    }
    return dse::SerialChain<double>::fromJoints("base", joints);
  }();
  return chain;
}

// Three Gaussian members, DDIM-10, 30 samples against 20 demonstrations.
dse::ComposedMmdObjective<double, dse::SerialChain<double>, Kernel> composedObjective() {
  const dse::SerialChain<double>& chain = cartesianChain();
  const dse::BetaSchedule schedule = dse::BetaSchedule::cosine(100);
  dse::ComposedSamplingSetup<double> setup;
  for (const Eigen::Vector3d& mu : {Eigen::Vector3d(0.4, 0, 0), Eigen::Vector3d(0, 0.4, 0), Eigen::Vector3d(0, 0, 0)})
    setup.members.emplace_back(dse::GaussianScoreModel<double>(schedule, mu, Eigen::Vector3d::Constant(0.0025)));
  setup.plan = dse::makeDdimPlan(schedule, {.num_inference_steps = 10});
  setup.normalizer = dse::Normalizer::identity(3);
  setup.horizon = 1;
  setup.observations.resize(30, 0);
  setup.seed = 4;
  dse::Batch<double> demos(20, 3);
  dse::Rng rng(9);
  for (dse::Index i = 0; i < demos.size(); ++i) demos.data()[i] = 0.2 + 0.05 * rng.normal();
  const dse::FkFeatures features = dse::computeFkFeatures(chain, demos, 1);
  const dse::FkKernel<Kernel> kernel(Kernel(dse::medianHeuristicGamma(features)), features);
  return {std::move(setup), chain, dse::MmdFkObjective<Kernel>(kernel, features.positions)};
}

// f(w) = |w - c|^2, broken on request.
struct Quadratic {
  Eigen::VectorXd c;
  bool exact = true;
  double gradient_scale = 1.0;  // != 1: a wrong gradient
  bool drifts = false;          // each evaluation adds 1e-9: not deterministic
  bool counts = true;
  bool nan_at_vertex = false;
  bool throws = false;
  long evaluations = 0;
  double drift = 0.0;

  [[nodiscard]] dse::Index numWeights() const { return c.size(); }
  [[nodiscard]] bool hasExactGradient() const { return exact; }
  [[nodiscard]] long numEvaluations() const { return evaluations; }
  double value(const Eigen::VectorXd& w) {
    if (throws) throw std::runtime_error("the member diverged");
    if (counts) ++evaluations;
    if (drifts) drift += 1e-9;
    if (nan_at_vertex && w.maxCoeff() == 1.0) return std::numeric_limits<double>::quiet_NaN();
    return (w - c).squaredNorm() + drift;
  }
  double valueAndGradient(const Eigen::VectorXd& w, Eigen::VectorXd& g) {
    g = gradient_scale * 2.0 * (w - c);
    return value(w);
  }
};
static_assert(dse::WeightObjective<Quadratic>);

const Eigen::Vector3d kCentre(0.2, 0.5, 0.3);

TEST(WeightObjectiveProperties, HoldForTheComposedMmdObjective) {
  auto f = composedObjective();
  ASSERT_TRUE(f.hasExactGradient());
  EXPECT_TRUE(dse::testing::weightObjectivePropertiesHold(f));
}

TEST(WeightObjectiveProperties, HoldForAMeanOfObjectivesWithAndWithoutExactGradients) {
  dse::MeanObjective<Quadratic> f({{kCentre}, {Eigen::Vector3d(1, 0, 0)}}, {1.0, 2.0});
  EXPECT_TRUE(dse::testing::weightObjectivePropertiesHold(f));
  f.parts()[1].exact = false;
  EXPECT_TRUE(dse::testing::weightObjectivePropertiesHold(f)) << "no gradient to check is not a failure";
}

TEST(WeightObjectiveProperties, EachCheckFailsOnABrokenObjective) {
  Quadratic wrong_gradient{kCentre};
  wrong_gradient.gradient_scale = 1.01;
  EXPECT_FALSE(dse::testing::weightObjectiveGradientIsExact(wrong_gradient));
  EXPECT_TRUE(dse::testing::weightObjectiveIsDeterministic(wrong_gradient));

  Quadratic drifting{kCentre};
  drifting.drifts = true;
  EXPECT_FALSE(dse::testing::weightObjectiveIsDeterministic(drifting));

  Quadratic uncounted{kCentre};
  uncounted.counts = false;
  EXPECT_FALSE(dse::testing::weightObjectiveCountsEvaluations(uncounted));

  Quadratic nan_vertex{kCentre};
  nan_vertex.nan_at_vertex = true;
  EXPECT_FALSE(dse::testing::weightObjectiveValuesAreFinite(nan_vertex));

  Quadratic throwing{kCentre};
  throwing.throws = true;
  const ::testing::AssertionResult r = dse::testing::weightObjectivePropertiesHold(throwing);
  EXPECT_FALSE(r);
  EXPECT_NE(std::string(r.message()).find("the member diverged"), std::string::npos) << r.message();

  Quadratic sound{kCentre};
  EXPECT_TRUE(dse::testing::weightObjectivePropertiesHold(sound));
}

}  // namespace
