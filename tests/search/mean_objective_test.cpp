#include "dse/search/mean_objective.hpp"

#include <gtest/gtest.h>

#include <vector>

#include "pool_runs.hpp"

namespace {

// f(w) = |w - c|^2 with an exact gradient (or none).
struct Quadratic {
  Eigen::VectorXd c;
  bool exact = true;
  long evaluations = 0;

  [[nodiscard]] dse::Index numWeights() const { return c.size(); }
  [[nodiscard]] bool hasExactGradient() const { return exact; }
  [[nodiscard]] long numEvaluations() const { return evaluations; }
  double value(const Eigen::VectorXd& w) {
    ++evaluations;
    return (w - c).squaredNorm();
  }
  double valueAndGradient(const Eigen::VectorXd& w, Eigen::VectorXd& g) {
    g = 2.0 * (w - c);
    return value(w);
  }
};
static_assert(dse::WeightObjective<Quadratic>);
static_assert(dse::WeightObjective<dse::MeanObjective<Quadratic>>);

TEST(MeanObjective, IsTheMeanOfItsPartsAndOfTheirGradients) {
  dse::MeanObjective<Quadratic> f({{Eigen::Vector3d(1, 0, 0)}, {Eigen::Vector3d(0, 1, 0)}});
  const Eigen::Vector3d w(0.2, 0.3, 0.5);
  // (|w - e1|^2 + |w - e2|^2) / 2 = ((0.64 + 0.09 + 0.25) + (0.04 + 0.49 + 0.25)) / 2
  EXPECT_DOUBLE_EQ(f.value(w), (0.98 + 0.78) / 2.0);
  Eigen::VectorXd g;
  EXPECT_DOUBLE_EQ(f.valueAndGradient(w, g), 0.88);
  EXPECT_LT((g - (2.0 * w - Eigen::Vector3d(1, 1, 0))).norm(), 1e-15);  // mean of 2(w - c_i)
  EXPECT_EQ(f.numEvaluations(), 2);
  EXPECT_TRUE(f.hasExactGradient());
  f.parts()[1].exact = false;
  EXPECT_FALSE(f.hasExactGradient());
}

TEST(MeanObjective, WeighsItsPartsAndGivesTheSameBitsOnAnyPool) {
  // c = (1, 3): (1 f_1 + 3 f_2) / 4.
  dse::MeanObjective<Quadratic> f({{Eigen::Vector3d(1, 0, 0)}, {Eigen::Vector3d(0, 1, 0)}}, {1.0, 3.0});
  EXPECT_EQ(f.partWeights(), (std::vector<double>{0.25, 0.75}));
  const Eigen::Vector3d w(0.2, 0.3, 0.5);
  EXPECT_DOUBLE_EQ(f.value(w), 0.25 * 0.98 + 0.75 * 0.78);
  Eigen::VectorXd g1, g2;
  const double v1 = dse::test::onPool(1, [&] { return f.valueAndGradient(w, g1); });
  bool dispatched = false;
  const double v2 = dse::test::onPool(
      2, [&] { return f.valueAndGradient(w, g2); }, &dispatched);
  EXPECT_TRUE(dispatched) << "the parts did not run on the pool";
  EXPECT_EQ(v1, v2);
  EXPECT_EQ(g1, g2);
  EXPECT_LT((g1 - (0.25 * 2.0 * (w - Eigen::Vector3d(1, 0, 0)) + 0.75 * 2.0 * (w - Eigen::Vector3d(0, 1, 0)))).norm(),
            1e-15);
  EXPECT_THROW(dse::MeanObjective<Quadratic>({{Eigen::Vector3d::Zero()}}, {0.0}), dse::InvalidArgument);
  EXPECT_THROW(dse::MeanObjective<Quadratic>({{Eigen::Vector3d::Zero()}}, {1.0, 2.0}), dse::InvalidArgument);
}

TEST(MeanObjective, RejectsNoPartsAndMismatchedParts) {
  EXPECT_THROW(dse::MeanObjective<Quadratic>(std::vector<Quadratic>{}), dse::InvalidArgument);
  EXPECT_THROW(dse::MeanObjective<Quadratic>({{Eigen::Vector3d::Zero()}, {Eigen::Vector2d::Zero()}}),
               dse::DimensionMismatch);
}

}  // namespace
