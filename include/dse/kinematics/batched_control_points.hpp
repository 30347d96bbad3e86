#pragma once
// batchedControlPointPositions: the control points of many configurations of a serial chain at
// once, kFkLanes configurations side by side (structure of arrays), so that every step of the
// forward kinematics (the running rotation's column updates, the translations, the sines and
// cosines) is one SIMD operation over the lanes. SerialChain::controlPointPositions evaluates one
// configuration at a time with scalar libm calls; this is the same recursion
// (dse/kinematics/serial_chain.hpp, "Frames") for the FK features of MMD-FK and any batch.
//
// batchedControlPointVjp is its vector-Jacobian product, g^T d points / d q for a cotangent g per
// configuration, from the same forward pass: for a revolute joint i with base-frame axis z_i
// through o_i (signed as the joint's angle), d p_m / d q_i = z_i x (p_m - o_i) for every control
// point m the joint moves, so
//
//   (g^T dp/dq)_i = z_i . (A_i - o_i x B_i),   A_i = sum_m p_m x g_m,   B_i = sum_m g_m
//
// over those points, and z_i . B_i for a prismatic joint: sums accumulated from the tip down, with
// no Jacobian formed (SerialChain::controlPointJacobians forms the 3M x n matrix per configuration).
//
// It agrees with the per-configuration path to a few ulps: the two differ only in the sines and
// cosines (dse/kinematics/lane_sincos.hpp) and in the order of a few additions. A configuration's
// result does not depend on the other rows or on its lane, so any split of a batch (threads,
// chunks) gives the same bits. Allocates nothing; thread-safe (reads only the geometry).

#include <algorithm>
#include <span>

#include <Eigen/Core>

#include "dse/assert.hpp"
#include "dse/batch.hpp"
#include "dse/kinematics/chain_geometry.hpp"
#include "dse/kinematics/lane_sincos.hpp"

namespace dse {

inline constexpr int kFkLanes = 8;
// Joints whose sines and cosines are computed in one call (dse/kinematics/lane_sincos.hpp).
inline constexpr int kFkSinCosJoints = 8;
// The most joints batchedControlPointVjp keeps axes for (on the stack).
inline constexpr Index kMaxBatchedVjpJoints = 16;

namespace detail {

// A rotation and a position per lane, each entry an Eigen array over the lanes (one SIMD register
// for 8 doubles on AVX-512), so the updates below are packet operations whatever the compiler's
// auto-vectoriser decides. Every entry is addressed by a compile-time index (the coordinate axes
// by a switch), which lets the compiler keep the frame in registers across the joints.
template <class Scalar>
struct LaneFrame {
  using Lanes = Eigen::Array<Scalar, kFkLanes, 1>;
  Lanes r[3][3];
  Lanes p[3];

  void setIdentity() {
    for (int a = 0; a < 3; ++a) {
      for (int b = 0; b < 3; ++b) r[a][b].setConstant(a == b ? Scalar(1) : Scalar(0));
      p[a].setZero();
    }
  }
  // r v for a constant v, row a.
  [[nodiscard]] Lanes rowTimes(int a, const Eigen::Matrix<Scalar, 3, 1>& v) const {
    return r[a][0] * v[0] + r[a][1] * v[1] + r[a][2] * v[2];
  }
  // p += r t for a constant t.
  void translate(const Eigen::Matrix<Scalar, 3, 1>& t) {
    for (int a = 0; a < 3; ++a) p[a] += rowTimes(a, t);
  }
  // r <- r m for a constant rotation. A signed permutation goes through the same product: its
  // products by 0 and +-1 and sums with 0 are exact, so it moves entries as the scalar path does.
  void rotate(const ConstantRotation<Scalar>& m) {
    if (m.kind == ConstantRotation<Scalar>::Kind::kIdentity) return;
    for (int a = 0; a < 3; ++a) {
      const Lanes r0 = r[a][0], r1 = r[a][1], r2 = r[a][2];
      for (int c = 0; c < 3; ++c) r[a][c] = r0 * m.matrix(0, c) + r1 * m.matrix(1, c) + r2 * m.matrix(2, c);
    }
  }
  // Rot(e_K, q): mixes only the two columns orthogonal to e_K.
  template <int K>
  void rotateAboutAxis(const Lanes& s, const Lanes& c) {
    constexpr int ca = (K + 1) % 3, cb = (K + 2) % 3;
    for (int a = 0; a < 3; ++a) {
      const Lanes x = r[a][ca], y = r[a][cb];
      r[a][ca] = c * x + s * y;
      r[a][cb] = c * y - s * x;
    }
  }
  template <int K>
  void slideAlongAxis(const Lanes& q) {
    for (int a = 0; a < 3; ++a) p[a] += r[a][K] * q;
  }
  // The motion of one joint by q (already signed for the fast path); s, c = sin q, cos q.
  void move(const ChainJoint<Scalar>& j, const Lanes& q, const Lanes& s, const Lanes& c) {
    if (j.type == JointType::kPrismatic) {
      switch (j.axis_index) {
        case 0:
          return slideAlongAxis<0>(q);
        case 1:
          return slideAlongAxis<1>(q);
        case 2:
          return slideAlongAxis<2>(q);
        default:
          for (int a = 0; a < 3; ++a) p[a] += rowTimes(a, j.axis) * q;
          return;
      }
    }
    switch (j.axis_index) {
      case 0:
        return rotateAboutAxis<0>(s, c);
      case 1:
        return rotateAboutAxis<1>(s, c);
      case 2:
        return rotateAboutAxis<2>(s, c);
      default:
        break;
    }
    // Rodrigues: Rot(u, q) = c I + s [u]x + (1 - c) u u^T.
    const Scalar u0 = j.axis[0], u1 = j.axis[1], u2 = j.axis[2];
    const Lanes v = Scalar(1) - c;
    const Lanes m[3][3] = {{c + v * (u0 * u0), v * (u0 * u1) - s * u2, v * (u0 * u2) + s * u1},
                           {v * (u1 * u0) + s * u2, c + v * (u1 * u1), v * (u1 * u2) - s * u0},
                           {v * (u2 * u0) - s * u1, v * (u2 * u1) + s * u0, c + v * (u2 * u2)}};
    for (int a = 0; a < 3; ++a) {
      const Lanes row[3] = {r[a][0], r[a][1], r[a][2]};
      for (int b = 0; b < 3; ++b) r[a][b] = row[0] * m[0][b] + row[1] * m[1][b] + row[2] * m[2][b];
    }
  }
};

// The signed angles of joints i .. i + kFkSinCosJoints - 1 (those the chain has) of rows c0 ..
// c0 + valid - 1, and their sines and cosines, in one call. Lanes past the batch repeat its last
// row, so that every lane holds a valid angle.
template <class Scalar, class Lanes>
void laneAngles(const ChainGeometry<Scalar>& geometry, const Eigen::Ref<const Batch<Scalar>>& q, Index c0, int valid,
                Index i, Lanes* angle, Lanes* sine, Lanes* cosine) {
  const Index n = static_cast<Index>(geometry.joints.size());
  const int joints = static_cast<int>(std::min<Index>(kFkSinCosJoints, n - i));
  for (int k = 0; k < joints; ++k) {
    const ChainJoint<Scalar>& jk = geometry.joints[static_cast<std::size_t>(i + k)];
    for (int l = 0; l < kFkLanes; ++l) {
      const Scalar qi = q(c0 + std::min(l, valid - 1), i + k);
      angle[k][l] = jk.axis_sign < 0 ? Scalar(-qi) : qi;
    }
  }
  static_assert(sizeof(Lanes) == kFkLanes * sizeof(Scalar), "laneSinCos reads the arrays of lanes as one array");
  laneSinCos(angle[0].data(), sine[0].data(), cosine[0].data(), joints * kFkLanes);
}

// One sweep of the lanes' frames from the base to the tip for rows [c0, c0 + valid) of q: at each
// joint i, before_move(i, joint) with the frame at the joint (translated and rotated, not yet
// moved by its angle), then at_frame(i) with frame i; at_frame(n) with the tip's frame.
template <class Scalar, class BeforeMove, class AtFrame>
void sweepLaneFrames(const ChainGeometry<Scalar>& geometry, const Eigen::Ref<const Batch<Scalar>>& q, Index c0,
                     int valid, LaneFrame<Scalar>& frame, BeforeMove&& before_move, AtFrame&& at_frame) {
  using Lanes = typename LaneFrame<Scalar>::Lanes;
  const Index n = static_cast<Index>(geometry.joints.size());
  Lanes angle[kFkSinCosJoints], sine[kFkSinCosJoints], cosine[kFkSinCosJoints];
  frame.setIdentity();
  for (Index i = 0; i < n; ++i) {
    const auto g = static_cast<int>(i % kFkSinCosJoints);
    if (g == 0) laneAngles(geometry, q, c0, valid, i, angle, sine, cosine);
    const ChainJoint<Scalar>& j = geometry.joints[static_cast<std::size_t>(i)];
    frame.translate(j.translation);
    frame.rotate(j.rotation);
    before_move(i, j);
    frame.move(j, angle[g], sine[g], cosine[g]);
    at_frame(i);
  }
  frame.translate(geometry.tip_translation);
  frame.rotate(geometry.tip_rotation);
  at_frame(n);
}

}  // namespace detail

// points (count x 3M, row c = [x_0 y_0 z_0 x_1 ...]) = the base-frame positions of the M control
// points (frame point_frames[m] in [0, n], offset column m of `offsets`) at each row of q
// (count x n joint positions). Inputs are checked by the caller (SerialChain).
template <class Scalar>
void batchedControlPointPositions(const ChainGeometry<Scalar>& geometry, std::span<const Index> point_frames,
                                  const Eigen::Matrix<Scalar, 3, Eigen::Dynamic>& offsets,
                                  const Eigen::Ref<const Batch<Scalar>>& q, Eigen::Ref<Batch<Scalar>> points) {
  constexpr int L = kFkLanes;
  using Lanes = typename detail::LaneFrame<Scalar>::Lanes;
  const Index count = q.rows();
  const auto num_points = static_cast<Index>(point_frames.size());
  DSE_ASSERT(q.cols() == static_cast<Index>(geometry.joints.size()) && points.rows() == count &&
             points.cols() == 3 * num_points);
  detail::LaneFrame<Scalar> frame;
  const auto emitPoints = [&](Index frame_index, Index c0, int valid) {
    for (Index m = 0; m < num_points; ++m) {
      if (point_frames[static_cast<std::size_t>(m)] != frame_index) continue;
      const Eigen::Matrix<Scalar, 3, 1> o = offsets.col(m);
      for (int a = 0; a < 3; ++a) {
        const Lanes out = frame.p[a] + frame.rowTimes(a, o);
        for (int l = 0; l < valid; ++l) points(c0 + l, 3 * m + a) = out[l];
      }
    }
  };
  for (Index c0 = 0; c0 < count; c0 += L) {
    const int valid = static_cast<int>(std::min<Index>(L, count - c0));
    detail::sweepLaneFrames(
        geometry, q, c0, valid, frame, [](Index, const ChainJoint<Scalar>&) {},
        [&](Index frame_index) { emitPoints(frame_index, c0, valid); });
  }
}

// grad (count x n), row c = cotangent.row(c) d points / d q at q.row(c): the vector-Jacobian
// product of batchedControlPointPositions (see the header comment), cotangent count x 3M in the
// points' layout. Inputs are checked by the caller (SerialChain).
template <class Scalar>
void batchedControlPointVjp(const ChainGeometry<Scalar>& geometry, std::span<const Index> point_frames,
                            const Eigen::Matrix<Scalar, 3, Eigen::Dynamic>& offsets,
                            const Eigen::Ref<const Batch<Scalar>>& q, const Eigen::Ref<const Batch<Scalar>>& cotangent,
                            Eigen::Ref<Batch<Scalar>> grad) {
  constexpr int L = kFkLanes;
  using Lanes = typename detail::LaneFrame<Scalar>::Lanes;
  const Index n = static_cast<Index>(geometry.joints.size()), count = q.rows();
  const auto num_points = static_cast<Index>(point_frames.size());
  DSE_ASSERT(q.cols() == n && cotangent.rows() == count && cotangent.cols() == 3 * num_points && grad.rows() == count &&
             grad.cols() == n);
  // Per joint its signed base-frame axis and a point on it; per frame the sums of p x g and g over
  // the control points on that frame.
  constexpr Index kMaxVjpJoints = kMaxBatchedVjpJoints;
  DSE_ASSERT(n <= kMaxVjpJoints);
  detail::LaneFrame<Scalar> frame;
  Lanes axis[kMaxVjpJoints][3], origin[kMaxVjpJoints][3], moment[kMaxVjpJoints + 1][3], force[kMaxVjpJoints + 1][3];
  const auto collectPoints = [&](Index frame_index, Index c0, int valid) {
    auto& a_sum = moment[frame_index];
    auto& b_sum = force[frame_index];
    for (int a = 0; a < 3; ++a) {
      a_sum[a].setZero();
      b_sum[a].setZero();
    }
    for (Index m = 0; m < num_points; ++m) {
      if (point_frames[static_cast<std::size_t>(m)] != frame_index) continue;
      const Eigen::Matrix<Scalar, 3, 1> o = offsets.col(m);
      Lanes p[3], g[3];
      for (int a = 0; a < 3; ++a) {
        p[a] = frame.p[a] + frame.rowTimes(a, o);
        for (int l = 0; l < L; ++l) g[a][l] = cotangent(c0 + std::min(l, valid - 1), 3 * m + a);
        b_sum[a] += g[a];
      }
      a_sum[0] += p[1] * g[2] - p[2] * g[1];
      a_sum[1] += p[2] * g[0] - p[0] * g[2];
      a_sum[2] += p[0] * g[1] - p[1] * g[0];
    }
  };
  for (Index c0 = 0; c0 < count; c0 += L) {
    const int valid = static_cast<int>(std::min<Index>(L, count - c0));
    // At each joint its axis in the base frame, signed as its angle: rotating about (or sliding
    // along) it leaves the frame's origin on the axis.
    const auto recordAxis = [&](Index i, const ChainJoint<Scalar>& j) {
      const Scalar sign = j.axis_sign < 0 ? Scalar(-1) : Scalar(1);
      for (int a = 0; a < 3; ++a) {
        axis[i][a] =
            (j.axis_index >= 0 && j.axis_index < 3 ? frame.r[a][j.axis_index] : frame.rowTimes(a, j.axis)) * sign;
        origin[i][a] = frame.p[a];
      }
    };
    detail::sweepLaneFrames(geometry, q, c0, valid, frame, recordAxis,
                            [&](Index frame_index) { collectPoints(frame_index, c0, valid); });
    // From the tip down: joint i moves the points of frames i .. n.
    Lanes a_sum[3], b_sum[3];
    for (int a = 0; a < 3; ++a) {
      a_sum[a] = moment[n][a];
      b_sum[a] = force[n][a];
    }
    for (Index i = n - 1; i >= 0; --i) {
      for (int a = 0; a < 3; ++a) {
        a_sum[a] += moment[i][a];
        b_sum[a] += force[i][a];
      }
      const auto& z = axis[i];
      Lanes out;
      if (geometry.joints[static_cast<std::size_t>(i)].type == JointType::kPrismatic) {
        out = z[0] * b_sum[0] + z[1] * b_sum[1] + z[2] * b_sum[2];
      } else {
        const auto& o = origin[i];
        const Lanes t0 = a_sum[0] - (o[1] * b_sum[2] - o[2] * b_sum[1]);
        const Lanes t1 = a_sum[1] - (o[2] * b_sum[0] - o[0] * b_sum[2]);
        const Lanes t2 = a_sum[2] - (o[0] * b_sum[1] - o[1] * b_sum[0]);
        out = z[0] * t0 + z[1] * t1 + z[2] * t2;
      }
      for (int l = 0; l < valid; ++l) grad(c0 + l, i) = out[l];
    }
  }
}

}  // namespace dse
