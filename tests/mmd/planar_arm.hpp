#pragma once
// A planar three-link arm modelling dse::KinematicChain for the MMD-FK tests: revolute joints about
// z at the base (height kBaseHeight) and at the ends of links 1 and 2; the control points are the
// ends of the three links. Data holds the running joint angle, so threads sharing one Data would
// corrupt each other's results.

#include <cmath>
#include <numbers>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/kinematics/kinematic_chain.hpp"
#include "dse/rng.hpp"

namespace dse::testing {

template <class Scalar_>
class PlanarArm {
 public:
  using Scalar = Scalar_;
  using VectorX = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;
  static constexpr double kBaseHeight = 0.25;

  struct Data {
    Scalar angle{0};
    Eigen::Matrix<Scalar, 3, 1> tip = Eigen::Matrix<Scalar, 3, 1>::Zero();
  };

  explicit PlanarArm(const Eigen::Vector3d& lengths = Eigen::Vector3d(0.5, 0.4, 0.3),
                     const Eigen::Vector3d& weights = Eigen::Vector3d(1.0, 1.0, 2.0))
      : lengths_(lengths.cast<Scalar>()), weights_(weights.cast<Scalar>()) {}

  [[nodiscard]] Index dof() const { return 3; }
  [[nodiscard]] Index numControlPoints() const { return 3; }
  [[nodiscard]] VectorX controlPointWeights() const { return weights_; }
  [[nodiscard]] VectorX lowerLimits() const { return VectorX::Constant(3, Scalar(-3)); }
  [[nodiscard]] VectorX upperLimits() const { return VectorX::Constant(3, Scalar(3)); }
  [[nodiscard]] Data makeData() const { return Data{}; }

  void controlPointPositions(Data& data, const VectorX& q, Eigen::Matrix<Scalar, 3, Eigen::Dynamic>& points) const {
    using std::cos;
    using std::sin;
    data.angle = Scalar(0);
    data.tip << Scalar(0), Scalar(0), Scalar(kBaseHeight);
    for (Index j = 0; j < 3; ++j) {
      data.angle += q[j];
      data.tip.x() += lengths_[j] * cos(data.angle);
      data.tip.y() += lengths_[j] * sin(data.angle);
      points.col(j) = data.tip;
    }
  }

 private:
  VectorX lengths_;
  VectorX weights_;
};

static_assert(KinematicChain<PlanarArm<double>>);
static_assert(KinematicChain<PlanarArm<float>>);

// `count` random swinging motions of the arm, `horizon` waypoints each (waypoint-major rows):
// q_j(k) = offset + a sin(2 pi k / H + phase + j) + noise N(0, noise^2), a ~ U(0.2, 0.4),
// phase ~ U(0, 2 pi). Different offsets give clearly different distributions.
inline Batch<double> armTrajectories(Rng& rng, Index count, Index horizon, double offset, double noise = 0.02) {
  Batch<double> q(count, horizon * 3);
  for (Index i = 0; i < count; ++i) {
    const double amplitude = rng.uniform(0.2, 0.4);
    const double phase = rng.uniform(0.0, 2.0 * std::numbers::pi);
    for (Index k = 0; k < horizon; ++k)
      for (Index j = 0; j < 3; ++j)
        q(i, k * 3 + j) =
            offset +
            amplitude * std::sin(2.0 * std::numbers::pi * static_cast<double>(k) / static_cast<double>(horizon) +
                                 phase + static_cast<double>(j)) +
            noise * rng.normal();
  }
  return q;
}

}  // namespace dse::testing
