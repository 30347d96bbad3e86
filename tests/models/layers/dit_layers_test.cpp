// The layers of the DiT denoiser: layer norm, tanh-GELU, SiLU and multi-head attention, against
// analytic values, PyTorch's numbers and central differences.

#include <gtest/gtest.h>

#include "random_batch.hpp"

#include <cmath>
#include <limits>
#include <vector>

#include "dse/models/layers/gelu.hpp"
#include "dse/models/layers/layer_norm.hpp"
#include "dse/models/layers/multi_head_attention.hpp"
#include "dse/models/layers/silu.hpp"
#include "dse/rng.hpp"

namespace {

using dse::Batch;
using dse::Index;
using dse::Rng;
using dse::Vector;

using dse::test::randomBatch;

double maxAbs(const auto& m) { return m.cwiseAbs().maxCoeff(); }

// Central differences of L(x) = sum(weights * f(x)) in every entry of x.
template <class F>
Batch<double> numericGradient(const Batch<double>& x, const Batch<double>& weights, F&& f, double h = 1e-6) {
  Batch<double> grad(x.rows(), x.cols()), shifted = x;
  for (Index i = 0; i < x.size(); ++i) {
    shifted.data()[i] = x.data()[i] + h;
    const double up = weights.cwiseProduct(f(shifted)).sum();
    shifted.data()[i] = x.data()[i] - h;
    grad.data()[i] = (up - weights.cwiseProduct(f(shifted)).sum()) / (2 * h);
    shifted.data()[i] = x.data()[i];
  }
  return grad;
}

TEST(LayerNorm, NormalisesEveryRow) {
  Batch<double> x(3, 4), y(3, 4);
  x << 1, 2, 3, 4,     //
      -2, -2, -2, -2,  //
      1e8, 1e8 + 1, 1e8 + 2, 1e8 + 3;
  Vector<double> rstd(3);
  dse::layerNorm<double>(x, y, rstd);
  // Row 0: mean 2.5, variance 1.25.
  const double r = 1.0 / std::sqrt(1.25 + 1e-6);
  EXPECT_NEAR(rstd[0], r, 1e-15);
  for (Index j = 0; j < 4; ++j) EXPECT_NEAR(y(0, j), (static_cast<double>(j) - 1.5) * r, 1e-15);
  // A constant row maps to exactly 0 (eps keeps r finite: 1 / sqrt(1e-6) = 1000).
  EXPECT_EQ(maxAbs(y.row(1)), 0.0);
  EXPECT_NEAR(rstd[1], 1000.0, 1e-9);
  // Two passes keep the digits of a row with a large offset.
  EXPECT_LT(maxAbs(y.row(2) - y.row(0)), 1e-8);
  // In place.
  Batch<double> z = x;
  dse::layerNorm<double>(z, z, rstd);
  EXPECT_EQ(z, y);
}

TEST(LayerNorm, BackwardMatchesCentralDifferences) {
  const Batch<double> x = randomBatch(6, 10, 1, 2.0), w = randomBatch(6, 10, 2);
  Batch<double> y(6, 10);
  Vector<double> rstd(6);
  dse::layerNorm<double>(x, y, rstd);
  Batch<double> dx = Batch<double>::Constant(6, 10, 0.5);  // accumulates onto what is there
  dse::layerNormBackward<double>(y, rstd, w, dx);
  const Batch<double> fd = numericGradient(x, w, [](const Batch<double>& v) {
    Batch<double> out(v.rows(), v.cols());
    Vector<double> r(v.rows());
    dse::layerNorm<double>(v, out, r);
    return out;
  });
  EXPECT_LT(maxAbs(dx.array() - 0.5 - fd.array()), 1e-8 * maxAbs(fd));
  EXPECT_GT(maxAbs(fd), 0.1);
  // The gradient of a normalised row is orthogonal to the constant direction.
  for (Index i = 0; i < 6; ++i) EXPECT_NEAR(dx.row(i).sum() - 0.5 * 10, 0.0, 1e-12);
}

TEST(LayerNorm, RejectsBadArguments) {
  Batch<double> x(2, 3), y(2, 4);
  Vector<double> r(2), r3(3);
  x.setOnes();
  EXPECT_THROW(dse::layerNorm<double>(x, y, r), dse::DimensionMismatch);
  EXPECT_THROW(dse::layerNorm<double>(x, x, r3), dse::DimensionMismatch);
  EXPECT_THROW(dse::layerNorm<double>(x, x, r, 0.0), dse::InvalidArgument);
  EXPECT_THROW(dse::layerNorm<double>(x, x, r, std::numeric_limits<double>::infinity()), dse::InvalidArgument);
  EXPECT_THROW(dse::layerNormBackward<double>(x, r, y, y), dse::DimensionMismatch);
}

TEST(Gelu, MatchesPyTorchsTanhApproximation) {
  Batch<double> z(1, 4), g(1, 4);
  z << 1.0, -1.0, 2.5, 0.0;
  dse::gelu<double>(z, g);
  // torch.nn.functional.gelu(x, approximate="tanh") in float64.
  EXPECT_NEAR(g(0, 0), 0.8411919906082768, 1e-15);
  EXPECT_NEAR(g(0, 1), -0.15880800939172324, 1e-15);
  EXPECT_NEAR(g(0, 2), 2.484915733910001, 1e-15);
  EXPECT_EQ(g(0, 3), 0.0);
  Batch<float> zf = z.cast<float>(), gf(1, 4);
  dse::gelu<float>(zf, gf);
  EXPECT_LT(maxAbs(gf.cast<double>() - g), 1e-6);
}

TEST(Gelu, BackwardMatchesCentralDifferences) {
  // Long rows cross the 256-entry segments of the backward pass.
  const Batch<double> z = randomBatch(3, 300, 1, 3.0), w = randomBatch(3, 300, 2);
  Batch<double> d = w;
  dse::geluBackward<double>(z, d);
  const Batch<double> fd = numericGradient(z, w, [](const Batch<double>& v) {
    Batch<double> out(v.rows(), v.cols());
    dse::gelu<double>(v, out);
    return out;
  });
  EXPECT_LT(maxAbs(d - fd), 1e-8 * maxAbs(fd));
}

TEST(Gelu, SaturatesWithoutOverflow) {
  Batch<float> z(1, 6), g(1, 6), d = Batch<float>::Ones(1, 6);
  z << 1e30f, -1e30f, 3e38f, -3e38f, 12.0f, -12.0f;
  dse::gelu<float>(z, g);
  dse::geluBackward<float>(z, d);
  EXPECT_EQ(g(0, 0), 1e30f);
  EXPECT_EQ(g(0, 1), 0.0f);
  EXPECT_EQ(g(0, 2), 3e38f);
  EXPECT_EQ(g(0, 3), 0.0f);
  EXPECT_EQ(g(0, 4), 12.0f);
  EXPECT_EQ(g(0, 5), 0.0f);
  Eigen::Matrix<float, 1, 6> slope;
  slope << 1, 0, 1, 0, 1, 0;
  EXPECT_EQ(d, slope);
  Batch<float> wrong(2, 6);
  EXPECT_THROW(dse::gelu<float>(z, wrong), dse::DimensionMismatch);
}

TEST(Silu, MatchesItsDefinitionAndHoldsTheFloor) {
  Batch<double> z(1, 5), y(1, 5), s(1, 5);
  z << 1.0, -1.0, 0.0, -800.0, 30.0;
  dse::silu<double>(z, y);
  for (Index j = 0; j < 3; ++j) EXPECT_NEAR(y(0, j), z(0, j) / (1.0 + std::exp(-z(0, j))), 1e-16);
  // Below the floor the value is the one at the floor: a tiny normal number, not a subnormal.
  const double at_floor = dse::kSiluFloor<double> / (1.0 + std::exp(-dse::kSiluFloor<double>));
  EXPECT_DOUBLE_EQ(y(0, 3), at_floor);
  EXPECT_TRUE(std::isnormal(y(0, 3)));
  EXPECT_DOUBLE_EQ(y(0, 4), 30.0 / (1.0 + std::exp(-30.0)));
  Batch<double> y2(1, 5);
  dse::silu<double>(z, y2, s);
  EXPECT_LT(maxAbs(y2 - y), 1e-15);
  Batch<float> zf(1, 1), yf(1, 1);
  zf << -1e30f;
  dse::silu<float>(zf, yf);
  EXPECT_TRUE(std::isnormal(yf(0, 0)));
  Batch<double> wrong(2, 5);
  EXPECT_THROW(dse::silu<double>(z, wrong), dse::DimensionMismatch);
}

TEST(Silu, BothBackwardFormsMatchCentralDifferences) {
  const Batch<double> z = randomBatch(3, 40, 3, 4.0), w = randomBatch(3, 40, 4);
  Batch<double> from_z = w, from_forward = w, y(3, 40), s(3, 40);
  dse::siluBackward<double>(z, from_z);
  dse::silu<double>(z, y, s);
  dse::siluBackward<double>(s, y, from_forward);
  const Batch<double> fd = numericGradient(z, w, [](const Batch<double>& v) {
    Batch<double> out(v.rows(), v.cols());
    dse::silu<double>(v, out);
    return out;
  });
  EXPECT_LT(maxAbs(from_z - fd), 1e-8 * maxAbs(fd));
  EXPECT_LT(maxAbs(from_forward - from_z), 1e-14 * maxAbs(fd));
}

TEST(MultiHeadAttention, UniformAndOneHotLimits) {
  const Index L = 4, C = 6, heads = 2;
  Batch<double> qkv = randomBatch(L, 3 * C, 1);
  Batch<double> probs(heads * L, L), out(L, C);
  // Zero queries: every score is 0, attention is uniform and the output is the mean value.
  qkv.leftCols(C).setZero();
  dse::multiHeadAttention<double>(qkv, heads, probs, out);
  EXPECT_LT(maxAbs(probs.array() - 0.25), 1e-15);
  for (Index i = 0; i < L; ++i) EXPECT_LT(maxAbs(out.row(i) - qkv.rightCols(C).colwise().mean()), 1e-15);
  // Query i parallel to key i with scores of ~1e4: attention is one-hot on the token itself, and
  // the max subtraction keeps exp finite.
  qkv.setZero();
  for (Index i = 0; i < L; ++i)
    for (Index h = 0; h < heads; ++h) {
      qkv(i, h * 3 + i % 3) = 200.0;
      qkv(i, C + h * 3 + i % 3) = 200.0 * (1.0 + 0.1 * static_cast<double>(i));
    }
  qkv.rightCols(C) = randomBatch(L, C, 2);
  dse::multiHeadAttention<double>(qkv, heads, probs, out);
  EXPECT_TRUE(probs.allFinite());
  // Tokens 0 and 3 share a direction; 3's key is longer, so row 0 attends to 3 and row 3 to itself.
  EXPECT_NEAR(probs(0, 3), 1.0, 1e-12);
  EXPECT_NEAR(probs(3, 3), 1.0, 1e-12);
  EXPECT_NEAR(probs(1, 1), 1.0, 1e-12);
  EXPECT_NEAR(probs(L + 2, 2), 1.0, 1e-12);
  EXPECT_LT(maxAbs(out.row(1) - qkv.row(1).rightCols(C)), 1e-12);
  // The weights far below the row's largest are held at e^-80 (float) / e^-700 (double) of it:
  // normal numbers, not subnormals.
  EXPECT_GE(probs.minCoeff(), std::numeric_limits<double>::min());
  EXPECT_NEAR(probs(0, 0), std::exp(-700.0), 1e-310);
  const Batch<float> qkv_f = qkv.cast<float>();
  Batch<float> probs_f(heads * L, L), out_f(L, C);
  dse::multiHeadAttention<float>(qkv_f, heads, probs_f, out_f);
  EXPECT_GE(probs_f.minCoeff(), std::numeric_limits<float>::min());
  EXPECT_EQ(probs_f(0, 3), 1.0f);
  EXPECT_LT(maxAbs(out_f.cast<double>() - out), 1e-6);
}

TEST(MultiHeadAttention, ProbabilitiesAreRowStochastic) {
  const Batch<double> qkv = randomBatch(7, 3 * 12, 3, 2.0);
  Batch<double> probs(3 * 7, 7), out(7, 12);
  dse::multiHeadAttention<double>(qkv, 3, probs, out);
  EXPECT_LT(maxAbs(probs.rowwise().sum().array() - 1.0), 1e-15);
  EXPECT_GE(probs.minCoeff(), 0.0);
  // Head 1 by hand: softmax(Q_1 K_1^T / 2) V_1, head dim 4.
  const Batch<double> s = qkv.middleCols(4, 4) * qkv.middleCols(16, 4).transpose() / 2.0;
  Batch<double> p = (s.colwise() - s.rowwise().maxCoeff()).array().exp();
  p = p.array().colwise() / p.rowwise().sum().array();
  EXPECT_LT(maxAbs(out.middleCols(4, 4) - p * qkv.middleCols(28, 4)), 1e-14);
}

TEST(MultiHeadAttention, BackwardMatchesCentralDifferences) {
  const Index L = 5, C = 8, heads = 2;
  const Batch<double> qkv = randomBatch(L, 3 * C, 4), w = randomBatch(L, C, 5);
  Batch<double> probs(heads * L, L), out(L, C), d_qkv(L, 3 * C), scratch(L, L);
  dse::multiHeadAttention<double>(qkv, heads, probs, out);
  dse::multiHeadAttentionBackward<double>(qkv, heads, probs, w, d_qkv, scratch);
  const Batch<double> fd = numericGradient(qkv, w, [&](const Batch<double>& v) {
    Batch<double> p(heads * L, L), o(L, C);
    dse::multiHeadAttention<double>(v, heads, p, o);
    return o;
  });
  EXPECT_LT(maxAbs(d_qkv - fd), 1e-8 * maxAbs(fd));
  EXPECT_GT(maxAbs(fd.leftCols(2 * C)), 0.01);  // queries and keys, not only values, get gradients
}

TEST(MultiHeadAttention, RejectsBadSizes) {
  const Batch<double> qkv = randomBatch(4, 18, 1);
  Batch<double> probs(8, 4), out(4, 6), d_qkv(4, 18), scratch(4, 4);
  EXPECT_THROW(dse::multiHeadAttention<double>(qkv, 4, probs, out), dse::DimensionMismatch);  // 4 does not divide 6
  EXPECT_THROW(dse::multiHeadAttention<double>(qkv, 0, probs, out), dse::DimensionMismatch);
  EXPECT_THROW(dse::multiHeadAttention<double>(qkv.leftCols(17), 1, probs, out), dse::DimensionMismatch);
  EXPECT_THROW(dse::multiHeadAttention<double>(qkv, 2, probs.topRows(7), out), dse::DimensionMismatch);
  EXPECT_THROW(dse::multiHeadAttentionBackward<double>(qkv, 2, probs, out, d_qkv, probs), dse::DimensionMismatch);
}

}  // namespace
