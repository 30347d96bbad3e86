// PackedWeights on every degenerate shape it can be given: no outputs, no inputs (an empty
// observation or embedding block of a layer), both, and products of no rows; from every source a
// model packs (row-major and column-major matrices, zero-width blocks of a wider matrix, transposes,
// matrices that own no storage). A matrix with no entries stores none and its product adds no term.
// The undefined behaviour these shapes once reached (a pointer offset from null storage) shows only
// under a sanitizer: scripts/sanitize.sh asan runs this file too.
#include <gtest/gtest.h>

#include <array>
#include <functional>
#include <string>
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

template <class Scalar>
using ColMajor = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;

// Every form of an n x k matrix a model hands to pack(), with its name; blocks lie inside a buffer
// that has storage (Eigen itself offsets the pointer of a block of an empty matrix).
template <class Scalar, class Stored>
std::vector<std::pair<std::string, std::function<void(PackedWeights<Scalar, Stored>&)>>> sources(Index n, Index k) {
  using W = PackedWeights<Scalar, Stored>;
  return {
      {"row-major", [=](W& w) { w.pack(Batch<Scalar>(n, k)); }},
      {"column-major", [=](W& w) { w.pack(ColMajor<Scalar>(n, k)); }},
      {"left block",
       [=](W& w) {
         const Batch<Scalar> wide = Batch<Scalar>::Ones(n + 2, k + 6);
         w.pack(wide.block(1, 0, n, k));
       }},
      {"middle block",
       [=](W& w) {
         const Batch<Scalar> wide = Batch<Scalar>::Ones(n + 2, k + 6);
         w.pack(wide.block(1, 3, n, k));
       }},
      {"right block",
       [=](W& w) {
         const Batch<Scalar> wide = Batch<Scalar>::Ones(n + 2, k + 6);
         w.pack(wide.block(1, 6, n, k));
       }},
      {"transpose",
       [=](W& w) {
         const Batch<Scalar> t = Batch<Scalar>::Ones(k, n);
         w.pack(t.transpose());
       }},
      {"transposed block",
       [=](W& w) {
         const Batch<Scalar> t = Batch<Scalar>::Ones(k + 4, n + 2);
         w.pack(t.block(2, 1, k, n).transpose());
       }},
  };
}

// y = bias (or 0) beside a sentinel column, for a product whose only term has no inputs, and the
// same with an initial sum; the term is skipped, so y equals a product without it to the bit.
template <class Scalar, class Stored>
void checkDegenerate() {
  using W = PackedWeights<Scalar, Stored>;
  constexpr Index P = W::kPanel;
  const Scalar sentinel = Scalar(-12345.5);
  std::uint64_t seed = 1;
  for (const Index n : {Index{0}, Index{1}, P - 1, P, P + 3, 3 * P + 1})
    for (const Index k : {Index{0}, Index{1}, Index{9}}) {
      if (n != 0 && k != 0) continue;
      for (const auto& [name, pack] : sources<Scalar, Stored>(n, k)) {
        const std::string shape = name + " " + std::to_string(n) + " x " + std::to_string(k);
        // Fresh, and over storage that held a larger matrix.
        W fresh, reused(randomBatch<Scalar>(2 * P + 1, 13, ++seed));
        for (W* w : {&fresh, &reused}) {
          pack(*w);
          ASSERT_EQ(w->outputs(), n) << shape;
          ASSERT_EQ(w->depth(), k) << shape;
          ASSERT_EQ(w->numPanels(), (n + P - 1) / P) << shape;
          ASSERT_EQ(w->bytes(), 0) << shape;
        }
        const W& w = reused;
        for (const Index rows : {Index{0}, Index{1}, Index{2}, Index{9}}) {
          const std::string at = shape + ", " + std::to_string(rows) + " rows";
          const Vector<Scalar> bias = randomBatch<Scalar>(n, 1, ++seed).col(0);
          // x has no entries when k = 0: no address, with a row stride as a block of a wider buffer has.
          const Batch<Scalar> x = randomBatch<Scalar>(rows, k, ++seed);
          const Scalar* x_data = k == 0 ? nullptr : x.data();
          const std::array operand{PackedOperand<Scalar, Stored>{x_data, k + 3, &w}};

          Batch<Scalar> y = Batch<Scalar>::Constant(rows, n + 1, sentinel);
          dse::packedProduct(operand, rows, bias.data(), y.data(), n + 1);
          for (Index i = 0; i < rows; ++i) {
            for (Index j = 0; j < n; ++j) ASSERT_EQ(y(i, j), bias[j]) << at;
            ASSERT_EQ(y(i, n), sentinel) << at << ": wrote past the outputs";
          }
          y.setConstant(sentinel);
          dse::packedProduct(operand, rows, nullptr, y.data(), n + 1);
          for (Index i = 0; i < rows; ++i) {
            for (Index j = 0; j < n; ++j) ASSERT_EQ(y(i, j), Scalar(0)) << at;
            ASSERT_EQ(y(i, n), sentinel) << at;
          }

          const Batch<Scalar> init = randomBatch<Scalar>(rows, n, ++seed);
          dse::packedProductOnto(init.data(), n, operand, rows, bias.data(), y.data(), n + 1);
          for (Index i = 0; i < rows; ++i)
            for (Index j = 0; j < n; ++j) ASSERT_EQ(y(i, j), init(i, j) + bias[j]) << at;

          Batch<Scalar> sum = randomBatch<Scalar>(rows, n, ++seed);
          const Batch<Scalar> before = sum;
          dse::packedProductAdd(std::span<const PackedOperand<Scalar, Stored>>(operand), rows, sum.data(), n);
          ASSERT_EQ(sum, before) << at << ": a product of no inputs changed an accumulated sum";

          if (n == 0) continue;
          // Beside an operand with inputs, the empty one changes no bit.
          const Index k2 = 5;
          const Batch<Scalar> m2 = randomBatch<Scalar>(n, k2, ++seed), x2 = randomBatch<Scalar>(rows, k2, ++seed);
          const W w2(m2);
          const std::array both{PackedOperand<Scalar, Stored>{x2.data(), k2, &w2}, operand[0]};
          const std::array alone{PackedOperand<Scalar, Stored>{x2.data(), k2, &w2}};
          Batch<Scalar> with(rows, n), without(rows, n);
          dse::packedProduct(both, rows, bias.data(), with.data(), n);
          dse::packedProduct(alone, rows, bias.data(), without.data(), n);
          ASSERT_EQ(with, without) << at;
        }
      }
    }
}

TEST(PackedWeightsDegenerate, NoOutputsOrNoInputsStoreNothingAndAddNoTermInFloat) { checkDegenerate<float, float>(); }
TEST(PackedWeightsDegenerate, NoOutputsOrNoInputsStoreNothingAndAddNoTermInDouble) {
  checkDegenerate<double, double>();
}
TEST(PackedWeightsDegenerate, NoOutputsOrNoInputsStoreNothingAndAddNoTermInHalf) {
  checkDegenerate<float, Eigen::half>();
}

// The weight gradient's product of a chunk of no samples (K = 0: dz has no rows, so no address)
// adds nothing; one of no outputs writes nothing.
TEST(PackedWeightsDegenerate, TransposedProductOfNoSamplesOrNoOutputsAddsNothing) {
  for (const Index n : {Index{0}, Index{3}, Index{40}})
    for (const Index k : {Index{0}, Index{6}}) {
      if (n != 0 && k != 0) continue;
      const Batch<double> x(k, n);  // the layer input: k samples x n
      PackedWeights<double> transposed;
      transposed.pack(x.transpose());
      for (const Index rows : {Index{0}, Index{1}, Index{17}}) {
        Batch<double> y = randomBatch<double>(rows, n, 7);
        const Batch<double> before = y;
        const Batch<double> a = randomBatch<double>(k, rows, 8);
        dse::packedProductAddTransposed(k == 0 ? nullptr : a.data(), rows, transposed, rows, y.data(), n);
        ASSERT_EQ(y, before) << n << " outputs, " << k << " samples, " << rows << " rows";
      }
    }
}

}  // namespace
