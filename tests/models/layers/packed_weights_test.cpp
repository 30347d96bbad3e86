#include "dse/models/layers/packed_weights.hpp"

#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <cstring>
#include <limits>

#include "random_batch.hpp"

namespace {

using dse::Batch;
using dse::Index;
using dse::PackedOperand;
using dse::PackedWeights;
using dse::Vector;
using dse::test::randomBatch;

// y = x1 m1^T + x2 m2^T + bias in long double, and the bound sum |x| |m| that rounding error
// scales with.
template <class Scalar>
void reference(const Batch<Scalar>& x1, const Batch<Scalar>& m1, const Batch<Scalar>& x2, const Batch<Scalar>& m2,
               const Scalar* bias, Batch<long double>& exact, Batch<long double>& magnitude) {
  const Index rows = x1.rows(), n = m1.rows();
  exact.setZero(rows, n);
  magnitude.setZero(rows, n);
  for (Index i = 0; i < rows; ++i)
    for (Index j = 0; j < n; ++j) {
      long double s = bias ? bias[j] : 0.0L, a = bias ? std::fabs(static_cast<long double>(bias[j])) : 0.0L;
      for (Index k = 0; k < x1.cols(); ++k) {
        s += static_cast<long double>(x1(i, k)) * m1(j, k);
        a += std::fabs(static_cast<long double>(x1(i, k)) * m1(j, k));
      }
      for (Index k = 0; k < x2.cols(); ++k) {
        s += static_cast<long double>(x2(i, k)) * m2(j, k);
        a += std::fabs(static_cast<long double>(x2(i, k)) * m2(j, k));
      }
      exact(i, j) = s;
      magnitude(i, j) = a;
    }
}

// Every remainder: rows 0 .. 2 kMaxRows + 1 and around 25 and 50; outputs below, at and past a
// packet and a panel; depths 1 .. 231; one and two operands; with and without a bias; an output
// stride wider than N, whose extra columns must stay untouched.
template <class Scalar>
void checkShapes() {
  using Weights = PackedWeights<Scalar>;
  constexpr int S = Weights::kPacketSize, P = Weights::kPanel;
  const Index outputs[] = {1, S - 1 > 0 ? S - 1 : 1, S, S + 1, P - 1, P, P + 1, 2 * P + S + 3, 224, 256};
  const Index depths[] = {1, 7, 64, 231};
  const Index rows_list[] = {0, 1, 2, 3, 5, 7, 8, 9, 16, 17, 25, 32, 50};
  std::uint64_t seed = 1;
  const Scalar sentinel = Scalar(-12345.5);
  for (Index n : outputs)
    for (Index k : depths)
      for (Index rows : rows_list)
        for (int two = 0; two < 2; ++two)
          for (int with_bias = 0; with_bias < 2; ++with_bias) {
            const Index k2 = two ? 7 : 0;
            const Batch<Scalar> m1 = randomBatch<Scalar>(n, k, ++seed), m2 = randomBatch<Scalar>(n, k2, ++seed);
            // Inputs inside wider buffers: the operands' row strides differ from their widths.
            const Batch<Scalar> x1_buffer = randomBatch<Scalar>(rows, k + 3, ++seed);
            const Batch<Scalar> x2_buffer = randomBatch<Scalar>(rows, k2 + 5, ++seed);
            const Batch<Scalar> x1 = x1_buffer.leftCols(k), x2 = x2_buffer.leftCols(k2);
            const Vector<Scalar> bias = randomBatch<Scalar>(n, 1, ++seed).col(0);
            const Weights w1(m1), w2(m2);
            const std::array operands{PackedOperand<Scalar>{x1_buffer.data(), k + 3, &w1},
                                      PackedOperand<Scalar>{x2_buffer.data(), k2 + 5, &w2}};
            Batch<Scalar> y = Batch<Scalar>::Constant(rows, n + 2, sentinel);
            dse::packedProduct(std::span(operands.data(), two ? 2 : 1), rows, with_bias ? bias.data() : nullptr,
                               y.data(), n + 2);
            Batch<long double> exact, magnitude;
            reference<Scalar>(x1, m1, x2, m2, with_bias ? bias.data() : nullptr, exact, magnitude);
            const long double eps = std::numeric_limits<Scalar>::epsilon();
            for (Index i = 0; i < rows; ++i) {
              for (Index j = 0; j < n; ++j) {
                const long double error = std::fabs(static_cast<long double>(y(i, j)) - exact(i, j));
                // The standard bound for a sum of k + k2 + 1 products, in units of eps.
                ASSERT_LE(error, static_cast<long double>(k + k2 + 2) * eps * magnitude(i, j))
                    << "rows " << rows << " outputs " << n << " depth " << k << " two " << two << " bias " << with_bias
                    << " at (" << i << ", " << j << ")";
              }
              ASSERT_EQ(y(i, n), sentinel) << "wrote past the outputs: rows " << rows << " outputs " << n;
              ASSERT_EQ(y(i, n + 1), sentinel);
            }
          }
}

TEST(PackedWeights, ProductMatchesAnExactSumForEveryRemainderInFloat) { checkShapes<float>(); }
TEST(PackedWeights, ProductMatchesAnExactSumForEveryRemainderInDouble) { checkShapes<double>(); }

// A row's result depends on that row alone: the same row in a product of 1, 7, 25 or 50 rows, at
// any position, has the same bits. This is what makes the models' results independent of the row
// chunks and so of the thread count.
TEST(PackedWeights, ARowsResultDoesNotDependOnTheOtherRows) {
  for (const Index n : {Index{224}, Index{512}}) {  // a single row takes several panels at a time
    const Batch<float> m = randomBatch<float>(n, 256, 3);
    const PackedWeights<float> w(m);
    const Batch<float> x = randomBatch<float>(50, 256, 4);
    const Vector<float> bias = randomBatch<float>(n, 1, 5).col(0);
    Batch<float> all(50, n);
    dse::packedProduct(std::array{PackedOperand<float>{x.data(), 256, &w}}, 50, bias.data(), all.data(), n);
    for (Index rows : {1, 7, 25}) {
      for (Index r0 = 0; r0 + rows <= 50; r0 += rows) {
        Batch<float> part(rows, n);
        dse::packedProduct(std::array{PackedOperand<float>{x.data() + r0 * 256, 256, &w}}, rows, bias.data(),
                           part.data(), n);
        ASSERT_EQ(std::memcmp(part.data(), all.data() + r0 * n, sizeof(float) * rows * n), 0)
            << rows << " rows from " << r0 << ", " << n << " outputs";
      }
    }
  }
}

// pack() reuses its storage and replaces the old weights entirely, also when the shape changes.
TEST(PackedWeights, RepackingReplacesTheWeights) {
  PackedWeights<double> w(randomBatch<double>(20, 9, 6));
  const Batch<double> m = randomBatch<double>(17, 5, 7), x = randomBatch<double>(3, 5, 8);
  w.pack(m);
  EXPECT_EQ(w.outputs(), 17);
  EXPECT_EQ(w.depth(), 5);
  Batch<double> y(3, 17);
  dse::packedProduct(std::array{PackedOperand<double>{x.data(), 5, &w}}, 3, nullptr, y.data(), 17);
  EXPECT_LT((y - x * m.transpose()).cwiseAbs().maxCoeff(), 1e-14);
}

// The weight gradient's product, y += A M^T with A read from its transpose a (K x rows, row stride
// wider than rows), has the bits of packedProductAdd on A copied out, for every remainder of rows
// and outputs; and packing a transpose (contiguous copies) equals packing the same matrix copied.
template <class Scalar>
void checkTransposedProduct() {
  using Weights = PackedWeights<Scalar>;
  constexpr int P = Weights::kPanel;
  std::uint64_t seed = 100;
  for (const Index n : {Index{1}, Index{P - 1}, Index{P + 3}, Index{2 * P + 5}, Index{256}})
    for (const Index k : {Index{1}, Index{13}, Index{128}})
      for (const Index rows : {Index{1}, Index{5}, Index{9}, Index{25}, Index{224}}) {
        const Batch<Scalar> x = randomBatch<Scalar>(k, n + 2, ++seed);     // the layer input: K samples x N
        const Batch<Scalar> a = randomBatch<Scalar>(k, rows + 3, ++seed);  // dz: K samples x rows
        Weights transposed, copied;
        transposed.pack(x.leftCols(n).transpose());
        const Batch<Scalar> x_t = x.leftCols(n).transpose();
        copied.pack(x_t);
        Batch<Scalar> y = randomBatch<Scalar>(rows, n + 1, ++seed), expected = y;
        dse::packedProductAddTransposed(a.data(), rows + 3, transposed, rows, y.data(), n + 1);
        const Batch<Scalar> a_rows = a.leftCols(rows).transpose();
        const std::array operand{PackedOperand<Scalar>{a_rows.data(), k, &copied}};
        dse::packedProductAdd(std::span<const PackedOperand<Scalar>>(operand), rows, expected.data(), n + 1);
        ASSERT_EQ(std::memcmp(y.data(), expected.data(), sizeof(Scalar) * static_cast<std::size_t>(y.size())), 0)
            << "rows " << rows << " outputs " << n << " depth " << k;
        // Written instead of added: the bits of adding onto zeros, whatever y held, and nothing
        // outside the rows x N block (the padding column) touched.
        Batch<Scalar> written = randomBatch<Scalar>(rows, n + 1, ++seed), onto_zeros = written;
        onto_zeros.leftCols(n).setZero();
        dse::packedProductTransposed(a.data(), rows + 3, transposed, rows, written.data(), n + 1);
        dse::packedProductAddTransposed(a.data(), rows + 3, transposed, rows, onto_zeros.data(), n + 1);
        ASSERT_EQ(
            std::memcmp(written.data(), onto_zeros.data(), sizeof(Scalar) * static_cast<std::size_t>(written.size())),
            0)
            << "rows " << rows << " outputs " << n << " depth " << k;
      }
}

TEST(PackedWeights, TransposedProductHasTheBitsOfTheProductOnTheCopiedTranspose) {
  checkTransposedProduct<float>();
  checkTransposedProduct<double>();
}

// Half-precision storage widens each entry exactly and sums in float: its product has the bits of
// the float product on the weights rounded to half, for every remainder of rows and outputs, one
// and two operands, with and without a bias; and it streams half the bytes.
TEST(PackedWeights, HalfStorageHasTheBitsOfTheFloatProductOnWeightsRoundedToHalf) {
  using Half = PackedWeights<float, Eigen::half>;
  constexpr int P = Half::kPanel;
  std::uint64_t seed = 200;
  for (const Index n : {Index{1}, Index{P - 1}, Index{P + 3}, Index{224}, Index{256}})
    for (const Index k : {Index{1}, Index{7}, Index{231}})
      for (const Index rows : {Index{1}, Index{5}, Index{8}, Index{25}})
        for (int with_bias = 0; with_bias < 2; ++with_bias) {
          const Batch<float> m1 = randomBatch<float>(n, k, ++seed), m2 = randomBatch<float>(n, 7, ++seed);
          const Batch<float> x1 = randomBatch<float>(rows, k, ++seed), x2 = randomBatch<float>(rows, 7, ++seed);
          const Vector<float> bias = randomBatch<float>(n, 1, ++seed).col(0);
          const Half h1(m1), h2(m2);
          const Batch<float> r1 = m1.cast<Eigen::half>().cast<float>(), r2 = m2.cast<Eigen::half>().cast<float>();
          const PackedWeights<float> f1(r1), f2(r2);
          EXPECT_EQ(2 * h1.bytes(), f1.bytes());
          Batch<float> y(rows, n), expected(rows, n);
          const float* b = with_bias ? bias.data() : nullptr;
          dse::packedProduct(std::array{PackedOperand<float, Eigen::half>{x1.data(), k, &h1},
                                        PackedOperand<float, Eigen::half>{x2.data(), 7, &h2}},
                             rows, b, y.data(), n);
          dse::packedProduct(
              std::array{PackedOperand<float>{x1.data(), k, &f1}, PackedOperand<float>{x2.data(), 7, &f2}}, rows, b,
              expected.data(), n);
          ASSERT_EQ(std::memcmp(y.data(), expected.data(), sizeof(float) * static_cast<std::size_t>(y.size())), 0)
              << "rows " << rows << " outputs " << n << " depth " << k << " bias " << with_bias;
        }
}

// A term computed once and passed as the initial sum continues the sum as its own leading operand
// would: packedProductOnto(X1 M1^T, {X2 M2^T}) has the bits of packedProduct({X1, X2}), also when
// the initial sum is y itself.
template <class Scalar>
void checkProductOnto() {
  using Weights = PackedWeights<Scalar>;
  constexpr int P = Weights::kPanel;
  std::uint64_t seed = 300;
  for (const Index n : {Index{1}, Index{P - 1}, Index{P + 3}, Index{2 * P + 5}})
    for (const Index k2 : {Index{1}, Index{64}})
      for (const Index rows : {Index{1}, Index{7}, Index{25}}) {
        const Batch<Scalar> m1 = randomBatch<Scalar>(n, 7, ++seed), m2 = randomBatch<Scalar>(n, k2, ++seed);
        const Batch<Scalar> x1 = randomBatch<Scalar>(rows, 7, ++seed), x2 = randomBatch<Scalar>(rows, k2, ++seed);
        const Vector<Scalar> bias = randomBatch<Scalar>(n, 1, ++seed).col(0);
        const Weights w1(m1), w2(m2);
        Batch<Scalar> expected(rows, n), init(rows, n + 2), y(rows, n), in_place(rows, n);
        dse::packedProduct(
            std::array{PackedOperand<Scalar>{x1.data(), 7, &w1}, PackedOperand<Scalar>{x2.data(), k2, &w2}}, rows,
            bias.data(), expected.data(), n);
        dse::packedProduct(std::array{PackedOperand<Scalar>{x1.data(), 7, &w1}}, rows, nullptr, init.data(), n + 2);
        dse::packedProductOnto(init.data(), n + 2, std::array{PackedOperand<Scalar>{x2.data(), k2, &w2}}, rows,
                               bias.data(), y.data(), n);
        in_place = init.leftCols(n);
        dse::packedProductOnto(in_place.data(), n, std::array{PackedOperand<Scalar>{x2.data(), k2, &w2}}, rows,
                               bias.data(), in_place.data(), n);
        const auto bytes = sizeof(Scalar) * static_cast<std::size_t>(y.size());
        ASSERT_EQ(std::memcmp(y.data(), expected.data(), bytes), 0) << "rows " << rows << " outputs " << n;
        ASSERT_EQ(std::memcmp(in_place.data(), expected.data(), bytes), 0)
            << "in place: rows " << rows << " outputs " << n;
      }
}

TEST(PackedWeights, ProductOntoAnInitialSumHasTheBitsOfTheSumWithItsOperand) {
  checkProductOnto<float>();
  checkProductOnto<double>();
}

}  // namespace
