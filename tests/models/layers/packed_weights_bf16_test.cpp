// bfloat16 products (PackedWeights<float, Eigen::bfloat16>) against vdpbf16ps's rule written out
// here, bit for bit, and against the exact sum within the rounding bound. This file is compiled
// twice: into dse_fuzz_replay_tests (the instruction, where the CPU has it; under ASan + UBSan,
// whose build targets no AVX512_BF16, the portable loop) and into dse_portable_bf16_tests, the
// release build without AVX512_BF16 (the portable loop).

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <initializer_list>
#include <limits>
#include <span>
#include <utility>
#include <vector>

#include "dse/models/layers/packed_weights.hpp"
#include "random_batch.hpp"

namespace {

using dse::Batch;
using dse::Index;
using dse::PackedOperand;
using dse::PackedWeights;
using dse::Vector;
using dse::test::randomBatch;

// The operands (X, M) of one product.
using Terms = std::vector<std::pair<const Batch<float>*, const Batch<float>*>>;

// sum_s X_s M_s^T + bias in long double, and the bound sum |x| |m| that rounding error scales with.
void exactSum(const Terms& terms, const float* bias, Batch<long double>& exact, Batch<long double>& magnitude) {
  const Index rows = terms[0].first->rows(), n = terms[0].second->rows();
  exact.setZero(rows, n);
  magnitude.setZero(rows, n);
  for (Index i = 0; i < rows; ++i)
    for (Index j = 0; j < n; ++j) {
      long double s = bias ? bias[j] : 0.0L, a = bias ? std::fabs(static_cast<long double>(bias[j])) : 0.0L;
      for (const auto& [x, m] : terms)
        for (Index k = 0; k < x->cols(); ++k) {
          const long double p = static_cast<long double>((*x)(i, k)) * (*m)(j, k);
          s += p;
          a += std::fabs(p);
        }
      exact(i, j) = s;
      magnitude(i, j) = a;
    }
}

// vdpbf16ps's rule, written out here independently of the library: x rounded to the nearest
// bfloat16, subnormals as zero.
float bfloat16Rounded(float x) {
  if (std::fabs(x) < std::numeric_limits<float>::min()) return std::copysign(0.0f, x);
  return static_cast<float>(Eigen::bfloat16(x));
}

// s + a b (exact product) rounded to nearest, a subnormal result flushed to zero.
float flushedAdd(float s, float a, float b) {
  const double v = static_cast<double>(s) + static_cast<double>(a) * b;  // a b is exact, v rounds once
  const auto f = static_cast<float>(v);
  return std::fabs(f) < std::numeric_limits<float>::min() ? std::copysign(0.0f, f) : f;
}

// One output of the bfloat16 product, in the instruction's order: from init, each operand in turn,
// k in pairs (2q + 1 before 2q), then plus the bias in float.
float bfloat16Output(const Terms& terms, Index i, Index j, float init, const float* bias) {
  float s = init;
  for (const auto& [x, m] : terms)
    for (Index q = 0; 2 * q < x->cols(); ++q) {
      if (2 * q + 1 < x->cols())
        s = flushedAdd(s, bfloat16Rounded((*x)(i, 2 * q + 1)), bfloat16Rounded((*m)(j, 2 * q + 1)));
      s = flushedAdd(s, bfloat16Rounded((*x)(i, 2 * q)), bfloat16Rounded((*m)(j, 2 * q)));
    }
  return bias ? s + bias[j] : s;
}

// bfloat16 products follow that rule to the bit, for every remainder of rows, outputs and depth
// (odd depths, and depths past the 256 entries rounded at a time), one and two operands, with and
// without a bias and an initial sum, writing nothing past the outputs; and they are within the
// rounding bound of the exact sum of the unrounded inputs. Release builds take vdpbf16ps where the
// CPU has AVX512_BF16; dse_portable_bf16_tests runs the same tests built without it, on the portable
// loop.
TEST(PackedWeights, Bfloat16ProductsFollowVdpbf16psToTheBit) {
  using Bf16 = PackedWeights<float, Eigen::bfloat16>;
  constexpr int S = Bf16::kPacketSize, P = Bf16::kPanel;
  std::uint64_t seed = 400;
  const float sentinel = -12345.5f;
  for (const Index n : {Index{1}, Index{S + 1}, Index{P - 1}, Index{P + 3}, Index{2 * P + S + 3}, Index{512}})
    for (const Index k : {Index{1}, Index{2}, Index{7}, Index{33}, Index{256}, Index{301}})
      for (const Index rows : {Index{0}, Index{1}, Index{5}, Index{8}, Index{9}, Index{25}})
        for (int variant = 0; variant < 3; ++variant) {
          const bool two = variant > 0, onto = variant == 2, with_bias = variant != 1;
          const Index k2 = 7;
          const Batch<float> m1 = randomBatch<float>(n, k, ++seed), m2 = randomBatch<float>(n, k2, ++seed);
          const Batch<float> x1_buffer = randomBatch<float>(rows, k + 3, ++seed);
          const Batch<float> x1 = x1_buffer.leftCols(k), x2 = randomBatch<float>(rows, k2, ++seed);
          const Batch<float> init = randomBatch<float>(rows, n, ++seed);
          const Vector<float> bias = randomBatch<float>(n, 1, ++seed).col(0);
          const Bf16 w1(m1), w2(m2);
          EXPECT_EQ(w1.bytes(), (n + S - 1) / S * S * ((k + 1) / 2 * 2) * 2);
          const std::array operands{PackedOperand<float, Eigen::bfloat16>{x1_buffer.data(), k + 3, &w1},
                                    PackedOperand<float, Eigen::bfloat16>{x2.data(), k2, &w2}};
          Batch<float> y = Batch<float>::Constant(rows, n + 2, sentinel);
          const float* b = with_bias ? bias.data() : nullptr;
          if (onto)
            dse::packedProductOnto(init.data(), n, operands, rows, b, y.data(), n + 2);
          else
            dse::packedProduct(std::span(operands.data(), two ? 2 : 1), rows, b, y.data(), n + 2);
          Terms terms{{&x1, &m1}};
          if (two) terms.emplace_back(&x2, &m2);
          Batch<long double> exact, magnitude;
          exactSum(terms, b, exact, magnitude);
          for (Index i = 0; i < rows; ++i) {
            for (Index j = 0; j < n; ++j) {
              const float start = onto ? init(i, j) : 0.0f;
              ASSERT_EQ(y(i, j), bfloat16Output(terms, i, j, start, b))
                  << "rows " << rows << " outputs " << n << " depth " << k << " variant " << variant << " at (" << i
                  << ", " << j << ")";
              // Each input within 2^-8 relative (8 significant bits), so each product within
              // 2^-7 + 2^-16, plus the float sum's rounding.
              const long double error = std::fabs(static_cast<long double>(y(i, j)) - start - exact(i, j));
              ASSERT_LE(error, (std::ldexp(1.0L, -7) + std::ldexp(1.0L, -16) + (k + k2 + 3) * std::ldexp(1.0L, -24)) *
                                   (magnitude(i, j) + std::fabs(static_cast<long double>(start))));
            }
            ASSERT_EQ(y(i, n), sentinel) << "wrote past the outputs: rows " << rows << " outputs " << n;
            ASSERT_EQ(y(i, n + 1), sentinel);
          }
        }
}

// The rule's edges: a subnormal input counts as zero, a subnormal sum is flushed to zero, and a
// value halfway between two bfloat16s rounds to the even one.
TEST(PackedWeights, Bfloat16ProductsFlushSubnormalsAndRoundToEven) {
  using Bf16 = PackedWeights<float, Eigen::bfloat16>;
  const float tiny = std::numeric_limits<float>::min();  // the smallest normal float
  const auto product = [](std::initializer_list<float> xs, std::initializer_list<float> ms) {
    const auto k = static_cast<Index>(xs.size());
    Batch<float> m(1, k), x(1, k), y(1, 1);
    std::copy(ms.begin(), ms.end(), m.data());
    std::copy(xs.begin(), xs.end(), x.data());
    const Bf16 w(m);
    dse::packedMultiply(x, w, nullptr, y);
    return y(0, 0);
  };
  EXPECT_EQ(product({tiny / 4, 0.0f}, {1.0f, 0.0f}), 0.0f);          // a subnormal x
  EXPECT_EQ(product({tiny * (1 - 0x1p-10f)}, {1.0f}), 0.0f);         // also one that would round up to normal
  EXPECT_EQ(product({1.0f, 0.0f}, {tiny / 4, 0.0f}), 0.0f);          // a subnormal weight
  EXPECT_EQ(product({tiny, 0.0f}, {0.5f, 0.0f}), 0.0f);              // tiny / 2 is subnormal: flushed
  EXPECT_EQ(product({tiny, 0.0f}, {1.0f, 0.0f}), tiny);              // the smallest normal is kept
  EXPECT_EQ(product({1.0f + 0x1p-8f, 0.0f}, {1.0f, 0.0f}), 1.0f);    // halfway: down to the even 1
  EXPECT_EQ(product({1.0f + 3 * 0x1p-8f}, {1.0f}), 1.0f + 0x1p-6f);  // halfway: up to the even one
  // Within a pair, k = 3 before k = 2: (1 - 1) + 2^-30 = 2^-30, where (1 + 2^-30) - 1 would be 0.
  EXPECT_EQ(product({1.0f, 0.0f, 0x1p-30f, -1.0f}, {1.0f, 0.0f, 1.0f, 1.0f}), 0x1p-30f);
}

// The packing reads a row-major matrix row by row, a column-major one (the reverse passes' W^T)
// column by column, and any other expression entry by entry: the same panels from each, every
// entry Eigen::bfloat16's rounding of the weight (ties to even, a NaN to the quiet NaN of its
// sign) and zero in the padding.
TEST(PackedWeights, Bfloat16PackingIsTheSameFromEveryLayout) {
  using Bf16 = PackedWeights<float, Eigen::bfloat16>;
  constexpr int P = Bf16::kPanel;
  std::uint64_t seed = 700;
  for (const Index n : {Index{1}, Index{P - 1}, Index{2 * P + 5}})
    for (const Index k : {Index{1}, Index{6}, Index{33}}) {
      Batch<float> m = randomBatch<float>(n, k, ++seed);
      m(0, 0) = 1.0f + 0x1p-8f;                 // halfway: to the even 1
      m(n - 1, k - 1) = -(1.0f + 3 * 0x1p-8f);  // halfway: to the even one above
      if (k > 1) m(0, 1) = -std::numeric_limits<float>::quiet_NaN();
      const Eigen::MatrixXf column_major = m;
      const Batch<float> transposed = m.transpose();
      const Bf16 rows(m), columns(column_major), of_transpose(transposed.transpose()), expression(m * 1.0f);
      ASSERT_EQ(rows.bytes(), columns.bytes());
      for (const Bf16* other : {&columns, &of_transpose, &expression})
        for (Index p = 0; p < rows.numPanels(); ++p) {
          const auto entries = static_cast<std::size_t>(rows.storedDepth() * rows.panelPackets(p) * Bf16::kPacketSize);
          ASSERT_EQ(std::memcmp(rows.panel(p), other->panel(p), sizeof(Eigen::bfloat16) * entries), 0)
              << "outputs " << n << " depth " << k << " panel " << p;
        }
      for (Index p = 0; p < rows.numPanels(); ++p) {
        const Index width = rows.panelPackets(p) * Bf16::kPacketSize;
        for (Index q = 0; q < rows.storedDepth() / 2; ++q)
          for (Index j = 0; j < width; ++j)
            for (Index h = 0; h < 2; ++h) {
              const Index row = p * P + j, col = 2 * q + h;
              const Eigen::bfloat16 expected =
                  row < n && col < k ? Eigen::bfloat16(m(row, col)) : Eigen::bfloat16(0.0f);
              ASSERT_EQ(Eigen::numext::bit_cast<std::uint16_t>(rows.panel(p)[2 * (q * width + j) + h]),
                        Eigen::numext::bit_cast<std::uint16_t>(expected))
                  << "outputs " << n << " depth " << k << " at (" << row << ", " << col << ")";
            }
      }
    }
}

}  // namespace
