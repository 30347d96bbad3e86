#pragma once
// The MMD two-sample permutation test (Gretton et al. 2012, Sec. 5; one-sided, "greater").
//
// Under H0: P = Q the pooled sample Z = X u Y is exchangeable, so relabelling it at random gives
// draws of MMD^2_u under H0. With B random relabellings,
//
//   p = (1 + #{b : MMD^2_u(perm_b) >= MMD^2_u(observed)}) / (1 + B),
//
// which is a valid p-value (P(p <= alpha) <= alpha under H0) and never 0. The pooled Gram matrix is
// computed once; each relabelling then costs O((m + n)^2) additions.
//
// Relabelling b draws the first set as a uniformly random m-subset by a partial Fisher-Yates
// shuffle of the identity with dse::Rng(seed, b), so the p-value depends on (data, B, seed) only,
// never on the number of threads. Permutations are spread over the default pool.

#include <algorithm>
#include <cstdint>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/mmd/fk_kernel.hpp"
#include "dse/mmd/mmd.hpp"
#include "dse/rng.hpp"
#include "dse/row_chunks.hpp"
#include "dse/thread_pool.hpp"

namespace dse {

struct PermutationTestResult {
  double statistic = 0.0;      // MMD^2_u of the observed split
  double p_value = 1.0;        // (1 + num_at_least) / (1 + num_permutations)
  Index num_at_least = 0;      // relabellings whose MMD^2_u >= statistic
  Index num_permutations = 0;  // B
};

namespace detail {
// MMD^2_u of the split in_first[i] (true = first set) of a pooled Gram matrix; one pass over the
// upper triangle. The observed statistic goes through the same code, so ties compare exactly.
inline double splitStatistic(const Eigen::MatrixXd& gram, const std::vector<char>& in_first, double m, double n) {
  double xx = 0.0, yy = 0.0, xy = 0.0;
  const Index total = gram.rows();
  for (Index j = 0; j < total; ++j) {
    const double* column = gram.col(j).data();
    const bool j_first = in_first[static_cast<std::size_t>(j)] != 0;
    for (Index i = 0; i < j; ++i) {
      const bool i_first = in_first[static_cast<std::size_t>(i)] != 0;
      if (i_first && j_first)
        xx += column[i];
      else if (!i_first && !j_first)
        yy += column[i];
      else
        xy += column[i];
    }
  }
  return 2.0 * xx / (m * (m - 1.0)) + 2.0 * yy / (n * (n - 1.0)) - 2.0 * xy / (m * n);
}
}  // namespace detail

// The test on a pooled Gram matrix whose first num_first rows/columns are X. Throws
// DimensionMismatch unless the matrix is square, InvalidArgument unless 2 <= m <= rows - 2,
// num_permutations >= 1 and every entry is finite.
[[nodiscard]] inline PermutationTestResult permutationTest(const Eigen::MatrixXd& pooled_gram, Index num_first,
                                                           Index num_permutations, std::uint64_t seed) {
  const Index total = pooled_gram.rows();
  if (pooled_gram.cols() != total)
    throw DimensionMismatch(
        formatMessage("permutationTest: the Gram matrix is ", total, " x ", pooled_gram.cols(), ", expected square"));
  const Index m = num_first, n = total - num_first;
  if (m < 2 || n < 2)
    throw InvalidArgument(
        formatMessage("permutationTest: needs at least 2 points per set, got m = ", m, " and n = ", n));
  if (num_permutations < 1)
    throw InvalidArgument(formatMessage("permutationTest: num_permutations must be >= 1, got ", num_permutations));
  if (!pooled_gram.allFinite()) throw InvalidArgument("permutationTest: the Gram matrix is not finite");

  const auto md = static_cast<double>(m), nd = static_cast<double>(n);
  std::vector<char> observed(static_cast<std::size_t>(total), 0);
  for (Index i = 0; i < m; ++i) observed[static_cast<std::size_t>(i)] = 1;
  const double statistic = detail::splitStatistic(pooled_gram, observed, md, nd);

  // Each relabelling has its own stream Rng(seed, b): the counts do not depend on the chunks.
  const RowChunks chunks = RowChunks::of(num_permutations, 32);
  ThreadPool& pool = currentThreadPool();
  std::vector<Index> at_least(static_cast<std::size_t>(chunks.count), 0);
  struct Scratch {
    std::vector<Index> order;
    std::vector<char> in_first;
  };
  std::vector<Scratch> scratch(static_cast<std::size_t>(pool.numThreads()));
  forEachRowChunk(chunks, [&](Index chunk, Index first, Index size, int worker) {
    Scratch& s = scratch[static_cast<std::size_t>(worker)];
    s.order.resize(static_cast<std::size_t>(total));
    s.in_first.resize(static_cast<std::size_t>(total));
    Index count = 0;
    for (Index b = first; b < first + size; ++b) {
      Rng rng(seed, static_cast<std::uint64_t>(b));
      for (Index i = 0; i < total; ++i) s.order[static_cast<std::size_t>(i)] = i;
      for (Index i = 0; i < m; ++i) {
        const auto j = i + static_cast<Index>(rng.below(static_cast<std::uint64_t>(total - i)));
        std::swap(s.order[static_cast<std::size_t>(i)], s.order[static_cast<std::size_t>(j)]);
      }
      std::fill(s.in_first.begin(), s.in_first.end(), 0);
      for (Index i = 0; i < m; ++i) s.in_first[static_cast<std::size_t>(s.order[static_cast<std::size_t>(i)])] = 1;
      if (detail::splitStatistic(pooled_gram, s.in_first, md, nd) >= statistic) ++count;
    }
    at_least[static_cast<std::size_t>(chunk)] = count;
  });

  PermutationTestResult result;
  result.statistic = statistic;
  result.num_permutations = num_permutations;
  for (const Index c : at_least) result.num_at_least += c;
  result.p_value = static_cast<double>(1 + result.num_at_least) / static_cast<double>(1 + num_permutations);
  return result;
}

// The test on FK features x (m x featureDim) and y (n x featureDim), m, n >= 2. Throws as
// FkKernel::requireFeatures and as above.
template <Kernel K>
[[nodiscard]] PermutationTestResult permutationTest(const FkKernel<K>& kernel, ConstBatchRef<double> x,
                                                    ConstBatchRef<double> y, Index num_permutations,
                                                    std::uint64_t seed) {
  return permutationTest(kernel.pooledGram(x, y), x.rows(), num_permutations, seed);
}

}  // namespace dse
