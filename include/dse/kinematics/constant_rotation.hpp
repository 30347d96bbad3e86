#pragma once
// ConstantRotation: a fixed rotation of a kinematic chain (a joint's or the tip's placement),
// applied on the right of a running rotation (r <- r * matrix). URDF places most joints with rpy in
// multiples of pi/2, whose cosines double rounds to 6e-17 rather than 0: a rotation within 1e-14 of
// a signed permutation is stored as that permutation exactly and only moves columns (column c of
// r * matrix is sign[c] * r.col(source[c])), which is exact and cheaper than a 3 x 3 product.
//
// classify() runs on double (the snap threshold needs double's resolution); cast() carries the
// result to float or ceres::Jet.

#include <array>
#include <cmath>

#include <Eigen/Core>

namespace dse {

template <class Scalar>
struct ConstantRotation {
  using Matrix3 = Eigen::Matrix<Scalar, 3, 3>;
  enum class Kind : int { kGeneral, kPermutation, kIdentity };

  Matrix3 matrix = Matrix3::Identity();
  Kind kind = Kind::kIdentity;
  std::array<int, 3> source{0, 1, 2};
  std::array<int, 3> sign{1, 1, 1};

  static ConstantRotation classify(const Matrix3& m) {
    using std::abs;
    ConstantRotation out{m, Kind::kGeneral};
    constexpr double kSnap = 1e-14;
    for (int c = 0; c < 3; ++c) {
      int found = -1;
      for (int r = 0; r < 3; ++r) {
        if (abs(abs(m(r, c)) - Scalar(1)) < Scalar(kSnap) && found < 0)
          found = r;
        else if (!(abs(m(r, c)) < Scalar(kSnap)))
          return out;
      }
      if (found < 0) return out;
      out.source[std::size_t(c)] = found;
      out.sign[std::size_t(c)] = m(found, c) > Scalar(0) ? 1 : -1;
    }
    out.matrix.setZero();
    for (int c = 0; c < 3; ++c) out.matrix(out.source[std::size_t(c)], c) = Scalar(out.sign[std::size_t(c)]);
    out.kind = out.matrix == Matrix3::Identity() ? Kind::kIdentity : Kind::kPermutation;
    return out;
  }

  void applyTo(Matrix3& r) const {
    if (kind == Kind::kIdentity) return;
    if (kind == Kind::kGeneral) {
      r = r * matrix;
      return;
    }
    const Matrix3 copy = r;
    for (int c = 0; c < 3; ++c) {
      if (sign[std::size_t(c)] > 0)
        r.col(c) = copy.col(source[std::size_t(c)]);
      else
        r.col(c) = -copy.col(source[std::size_t(c)]);
    }
  }

  template <class T>
  [[nodiscard]] ConstantRotation<T> cast() const {
    return {matrix.template cast<T>(), typename ConstantRotation<T>::Kind(int(kind)), source, sign};
  }
};

}  // namespace dse
