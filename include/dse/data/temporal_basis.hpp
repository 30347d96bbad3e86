#pragma once
// TemporalBasis: a linear representation of a trajectory by K coefficients per joint.
//
//   x(h, j) = sum_k Phi(h, k) c(k, j)      h = 0..H-1 waypoints, k = 0..K-1, j = 0..dof-1
//
// decode applies the synthesis matrix Phi (H x K), encode its least-squares inverse
// A = (Phi^T Phi)^-1 Phi^T (K x H), and decodeTranspose applies Phi^T, which carries a cotangent
// on the waypoints back to the coefficients (the adjoint of decode). A policy diffuses in
// coefficient space: a sample is smooth by construction whatever error the denoiser leaves in it,
// because every sample lies in the span of K smooth functions.
//
// Kinds:
//   kIdentity  K = H, Phi = I: the waypoints themselves
//   kDct       the first K functions of the orthonormal DCT-II, Phi(h, k) = s_k cos(pi (h + 1/2) k / H),
//              s_0 = sqrt(1/H), s_k = sqrt(2/H): Phi^T Phi = I, so A = Phi^T
//   kBSpline   K >= 4 control points of a clamped uniform cubic B-spline sampled at H evenly spaced
//              parameters in [0, 1]; the first and last waypoints are the first and last control points
//
// Standardised coefficients. A smooth motion's coefficients differ in size by orders of magnitude
// (the DCT's first is sqrt(H) times the mean, the twelfth ~1e-3), while a denoiser works best, and
// x0-clipping only makes sense, when every coordinate has unit spread. withStandardization(n) makes
// the basis' coefficients c_std = (c - shift) / scale per coefficient and joint (n: a Normalizer of
// dimension K * dof, see standardizedOn); decode and decodeTranspose include the affine step, so
// decode(encode(x)) is the projection of x whatever the scaling. A standardised basis is for one dof.
//
// Batches are one trajectory per row, waypoint-major (dse/batch.hpp): H * dof columns in joint
// space, K * dof coefficient-major columns in coefficient space. The basis acts per joint and the
// per-joint Normalizer acts per waypoint, so they commute for the identity; for the others the
// convention is fixed: normalise the joints, then encode (a policy's model space is the coefficients
// of the normalised trajectory).
//
// Like the normaliser, the basis is part of a policy: the noise predictions of policies in different
// bases must not be summed, so a composition requires every declared basis to be the same one
// (requireSame, InvalidArgument naming both). Immutable; all methods are const and thread-safe, and
// encode / decode allocate nothing.

#include <algorithm>
#include <cmath>
#include <numbers>
#include <string>
#include <type_traits>

#include <Eigen/Core>
#include <Eigen/QR>

#include "dse/batch.hpp"
#include "dse/data/normalizer.hpp"
#include "dse/error.hpp"

namespace dse {

class TemporalBasis {
 public:
  enum class Kind : int { kIdentity = 0, kDct = 1, kBSpline = 2 };

  // The empty basis (horizon 0): "none given"; a policy takes the identity of its horizon instead.
  TemporalBasis() = default;

  // InvalidArgument unless horizon >= 1 and K is in [1, horizon] (identity: K = horizon; B-spline:
  // K in [4, horizon]) and horizon x K is at most kMaxEntries: the basis holds six H x K matrices
  // (a B-spline's also costs K^2 H to build), and a policy file's few bytes must not ask for more.
  static TemporalBasis make(Kind kind, Index horizon, Index coefficients) {
    const char* name = kindName(kind);
    if (horizon < 1 || horizon > kMaxHorizon)
      throw InvalidArgument(
          formatMessage("TemporalBasis(", name, "): horizon = ", horizon, " is outside [1, ", kMaxHorizon, "]"));
    const Index lowest = kind == Kind::kBSpline ? 4 : 1;
    if (coefficients < lowest || coefficients > horizon || (kind == Kind::kIdentity && coefficients != horizon))
      throw InvalidArgument(formatMessage("TemporalBasis(", name, "): ", coefficients, " coefficients for horizon ",
                                          horizon, " (need ", kind == Kind::kIdentity ? "exactly the horizon" : "",
                                          kind == Kind::kIdentity ? "" : formatMessage(lowest, " .. horizon"), ")"));
    if (horizon * coefficients > kMaxEntries)
      throw InvalidArgument(formatMessage("TemporalBasis(", name, "): horizon ", horizon, " x ", coefficients,
                                          " coefficients = ", horizon * coefficients, " entries, more than ",
                                          kMaxEntries));
    TemporalBasis b;
    b.kind_ = kind;
    b.synthesis_.resize(horizon, coefficients);
    switch (kind) {
      case Kind::kIdentity:
        b.synthesis_.setIdentity();
        break;
      case Kind::kDct:
        b.synthesis_ = dctSynthesis(horizon, coefficients);
        break;
      case Kind::kBSpline:
        b.synthesis_ = bsplineSynthesis(horizon, coefficients);
        break;
    }
    if (kind == Kind::kBSpline)
      b.analysis_ = (b.synthesis_.transpose() * b.synthesis_).ldlt().solve(b.synthesis_.transpose());
    else
      b.analysis_ = b.synthesis_.transpose();
    b.synthesis_f_ = b.synthesis_.cast<float>();
    b.analysis_f_ = b.analysis_.cast<float>();
    b.transpose_f_ = b.synthesis_f_.transpose();
    b.transpose_ = b.synthesis_.transpose();
    return b;
  }
  static TemporalBasis identity(Index horizon) { return make(Kind::kIdentity, horizon, horizon); }
  static TemporalBasis dct(Index horizon, Index coefficients) { return make(Kind::kDct, horizon, coefficients); }
  static TemporalBasis bspline(Index horizon, Index coefficients) {
    return make(Kind::kBSpline, horizon, coefficients);
  }

  [[nodiscard]] bool empty() const { return synthesis_.size() == 0; }
  [[nodiscard]] Kind kind() const { return kind_; }
  [[nodiscard]] Index horizon() const { return synthesis_.rows(); }
  [[nodiscard]] Index numCoefficients() const { return synthesis_.cols(); }
  // Phi (H x K) and A (K x H), without the standardisation.
  [[nodiscard]] const Eigen::MatrixXd& synthesis() const { return synthesis_; }
  [[nodiscard]] const Eigen::MatrixXd& analysis() const { return analysis_; }
  // The per-coefficient standardisation (dimension K * dof), or an empty Normalizer (dimension 0).
  [[nodiscard]] const Normalizer& standardization() const { return standardization_; }
  [[nodiscard]] bool isStandardized() const { return standardization_.dim() > 0; }

  // This basis with coefficients standardised by `n`; DimensionMismatch unless n.dim() is a positive
  // multiple of K (K * dof), InvalidArgument for an empty basis.
  [[nodiscard]] TemporalBasis withStandardization(Normalizer n) const {
    if (empty()) throw InvalidArgument("TemporalBasis::withStandardization: the basis is empty");
    if (n.dim() != 0 && n.dim() % numCoefficients() != 0)
      throw DimensionMismatch(formatMessage("TemporalBasis::withStandardization: a normaliser of dimension ", n.dim(),
                                            " for ", numCoefficients(), " coefficients per joint"));
    TemporalBasis b = *this;
    b.standardization_ = std::move(n);
    return b;
  }
  // This basis standardised (kind: kGaussian or kMinMax per coefficient) on the coefficients of
  // `trajectories` (B x H * dof, normalised joints). Throws as Normalizer::fit and encode.
  [[nodiscard]] TemporalBasis standardizedOn(Normalizer::Kind kind, ConstBatchRef<double> trajectories) const {
    const TemporalBasis plain = withStandardization({});
    const Batch<double> c = plain.encode<double>(trajectories);
    return withStandardization(Normalizer::fit(kind, c, c.cols()));
  }

  // coefficients = standardise(A x) per joint: B x H*dof -> B x K*dof.
  template <class Scalar>
  void encode(ConstBatchRef<Scalar> trajectories, BatchRef<Scalar> coefficients) const {
    apply<Scalar>("encode", matrix<Scalar>(analysis_, analysis_f_), trajectories, coefficients);
    if (isStandardized()) standardization_.normalize<Scalar>(coefficients);
  }
  // trajectories = Phi destandardise(c) per joint: B x K*dof -> B x H*dof.
  template <class Scalar>
  void decode(ConstBatchRef<Scalar> coefficients, BatchRef<Scalar> trajectories) const {
    if (!isStandardized())
      return apply<Scalar>("decode", matrix<Scalar>(synthesis_, synthesis_f_), coefficients, trajectories);
    // Phi (c * scale + shift) = (Phi c) * scale + Phi shift per joint, done coefficient by coefficient
    // so no intermediate batch is needed.
    checkShapes<Scalar>("decode", numCoefficients(), horizon(), coefficients, trajectories);
    const Index K = numCoefficients(), H = horizon(), dof = coefficients.cols() / K;
    requireStandardizedDof("decode", dof);
    const auto& phi = matrix<Scalar>(synthesis_, synthesis_f_);
    const Eigen::VectorXd& shift = standardization_.shift();
    const Eigen::VectorXd& scale = standardization_.scale();
    for (Index b = 0; b < coefficients.rows(); ++b)
      for (Index h = 0; h < H; ++h)
        for (Index j = 0; j < dof; ++j) {
          Scalar sum = 0;
          for (Index k = 0; k < K; ++k)
            sum += phi(h, k) * (coefficients(b, k * dof + j) * static_cast<Scalar>(scale[k * dof + j]) +
                                static_cast<Scalar>(shift[k * dof + j]));
          trajectories(b, h * dof + j) = sum;
        }
  }
  // The adjoint of decode, scale * Phi^T g per joint: B x H*dof -> B x K*dof.
  template <class Scalar>
  void decodeTranspose(ConstBatchRef<Scalar> cotangent, BatchRef<Scalar> coefficients) const {
    apply<Scalar>("decodeTranspose", matrix<Scalar>(transpose_, transpose_f_), cotangent, coefficients);
    if (!isStandardized()) return;
    requireStandardizedDof("decodeTranspose", coefficients.cols() / numCoefficients());
    for (Index b = 0; b < coefficients.rows(); ++b)
      for (Index c = 0; c < coefficients.cols(); ++c)
        coefficients(b, c) *= static_cast<Scalar>(standardization_.scale()[c]);
  }

  // Allocating forms.
  template <class Scalar>
  [[nodiscard]] Batch<Scalar> encode(ConstBatchRef<Scalar> trajectories) const {
    Batch<Scalar> out(trajectories.rows(), outputCols(trajectories.cols(), horizon(), numCoefficients(), "encode"));
    encode<Scalar>(trajectories, out);
    return out;
  }
  template <class Scalar>
  [[nodiscard]] Batch<Scalar> decode(ConstBatchRef<Scalar> coefficients) const {
    Batch<Scalar> out(coefficients.rows(), outputCols(coefficients.cols(), numCoefficients(), horizon(), "decode"));
    decode<Scalar>(coefficients, out);
    return out;
  }

  friend bool operator==(const TemporalBasis& a, const TemporalBasis& b) {
    return a.kind_ == b.kind_ && a.horizon() == b.horizon() && a.numCoefficients() == b.numCoefficients() &&
           a.standardization_ == b.standardization_;
  }

  // Throws InvalidArgument unless `other` is this basis; `what` names the pair.
  void requireSame(const TemporalBasis& other, const std::string& what) const {
    if (!(*this == other))
      throw InvalidArgument(formatMessage(what, ": temporal bases differ (", describe(), " vs ", other.describe(),
                                          "); all composed policies must share one"));
  }

  [[nodiscard]] std::string describe() const {
    std::string out = formatMessage(kindName(kind_), " K ", numCoefficients(), " of horizon ", horizon());
    if (isStandardized()) out += formatMessage(", standardised (", standardization_.describe(), ")");
    return out;
  }

  static const char* kindName(Kind kind) {
    switch (kind) {
      case Kind::kIdentity:
        return "identity";
      case Kind::kDct:
        return "dct";
      case Kind::kBSpline:
        return "bspline";
    }
    return "unknown";
  }

  static constexpr Index kMaxHorizon = Index{1} << 16;
  // The most entries horizon x K of a basis: 8 MiB per double matrix (the identity up to horizon 1024).
  static constexpr Index kMaxEntries = Index{1} << 20;

 private:
  using RowMajor = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

  static Eigen::MatrixXd dctSynthesis(Index H, Index K) {
    Eigen::MatrixXd phi(H, K);
    for (Index k = 0; k < K; ++k) {
      const double s = std::sqrt((k == 0 ? 1.0 : 2.0) / static_cast<double>(H));
      for (Index h = 0; h < H; ++h)
        phi(h, k) = s * std::cos(std::numbers::pi * (static_cast<double>(h) + 0.5) * static_cast<double>(k) /
                                 static_cast<double>(H));
    }
    return phi;
  }

  // Cox-de Boor on the clamped knot vector 0,0,0,0, 1/(K-3), ..., 1,1,1,1 (K + 4 knots).
  static Eigen::MatrixXd bsplineSynthesis(Index H, Index K) {
    constexpr int p = 3;
    const Index spans = K - p;
    Eigen::VectorXd knots(K + p + 1);
    for (Index i = 0; i < knots.size(); ++i)
      knots[i] = std::clamp(static_cast<double>(i - p) / static_cast<double>(spans), 0.0, 1.0);
    Eigen::MatrixXd phi = Eigen::MatrixXd::Zero(H, K);
    Eigen::VectorXd n(K + p);
    for (Index h = 0; h < H; ++h) {
      const double u = H == 1 ? 0.0 : static_cast<double>(h) / static_cast<double>(H - 1);
      // Degree 0: the half-open span holding u, the last span closed at u = 1.
      for (Index i = 0; i < K + p; ++i)
        n[i] = (knots[i] <= u && u < knots[i + 1]) || (u == 1.0 && knots[i] < 1.0 && knots[i + 1] == 1.0) ? 1.0 : 0.0;
      for (int d = 1; d <= p; ++d)
        for (Index i = 0; i + d < K + p; ++i) {
          const double left = knots[i + d] - knots[i], right = knots[i + d + 1] - knots[i + 1];
          n[i] = (left > 0.0 ? (u - knots[i]) / left * n[i] : 0.0) +
                 (right > 0.0 ? (knots[i + d + 1] - u) / right * n[i + 1] : 0.0);
        }
      phi.row(h) = n.head(K).transpose();
    }
    return phi;
  }

  template <class Scalar>
  static const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>& matrix(const Eigen::MatrixXd& d,
                                                                             const Eigen::MatrixXf& f) {
    static_assert(std::is_same_v<Scalar, double> || std::is_same_v<Scalar, float>,
                  "TemporalBasis: float or double batches");
    if constexpr (std::is_same_v<Scalar, double>)
      return d;
    else
      return f;
  }

  static Index outputCols(Index cols, Index in_len, Index out_len, const char* who) {
    if (in_len == 0 || cols % in_len != 0 || cols == 0)
      throw DimensionMismatch(formatMessage("TemporalBasis::", who, ": ", cols, " columns are not whole ", in_len,
                                            "-step trajectories of one or more joints"));
    return cols / in_len * out_len;
  }

  template <class Scalar>
  void checkShapes(const char* who, Index in_len, Index out_len, ConstBatchRef<Scalar> in,
                   ConstBatchRef<Scalar> out) const {
    if (empty()) throw InvalidArgument(formatMessage("TemporalBasis::", who, ": the basis is empty"));
    const Index expected = outputCols(in.cols(), in_len, out_len, who);
    if (out.rows() != in.rows() || out.cols() != expected)
      throw DimensionMismatch(formatMessage("TemporalBasis::", who, ": output is ", out.rows(), " x ", out.cols(),
                                            ", expected ", in.rows(), " x ", expected));
  }

  void requireStandardizedDof(const char* who, Index dof) const {
    if (dof * numCoefficients() != standardization_.dim())
      throw DimensionMismatch(formatMessage("TemporalBasis::", who, ": ", dof,
                                            " joints, but the standardisation is for ",
                                            standardization_.dim() / numCoefficients()));
  }

  // out_b (rows(m) x dof) = m (rows x cols) in_b (cols x dof) for every row b, the rows viewed as
  // row-major step x joint matrices.
  template <class Scalar>
  void apply(const char* who, const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>& m, ConstBatchRef<Scalar> in,
             BatchRef<Scalar> out) const {
    checkShapes<Scalar>(who, m.cols(), m.rows(), in, out);
    if (kind_ == Kind::kIdentity) {
      out = in;
      return;
    }
    const Index dof = in.cols() / m.cols();
    using Block = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
    for (Index b = 0; b < in.rows(); ++b) {
      const Eigen::Map<const Block> x(in.row(b).data(), m.cols(), dof);
      Eigen::Map<Block> y(out.row(b).data(), m.rows(), dof);
      y.noalias() = m * x;
    }
  }

  Kind kind_ = Kind::kIdentity;
  Normalizer standardization_;  // dimension 0: none
  Eigen::MatrixXd synthesis_, analysis_, transpose_;
  Eigen::MatrixXf synthesis_f_, analysis_f_, transpose_f_;
};

}  // namespace dse
