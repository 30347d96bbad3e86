#include "dse/thread_pool.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <numeric>
#include <set>
#include <stdexcept>
#include <vector>

namespace {

TEST(ThreadPool, RunsEveryIndexExactlyOnce) {
  for (int threads : {1, 2, 3, 8}) {
    dse::ThreadPool pool(threads);
    std::vector<std::atomic<int>> hits(1000);
    pool.parallelFor(1000, [&](dse::Index i, int worker) {
      EXPECT_GE(worker, 0);
      EXPECT_LT(worker, pool.numThreads());
      hits[static_cast<std::size_t>(i)].fetch_add(1);
    });
    for (auto& h : hits) EXPECT_EQ(h.load(), 1);
  }
}

TEST(ThreadPool, ReusableManyTimes) {
  dse::ThreadPool pool(2);
  std::atomic<long> total{0};
  for (int round = 0; round < 2000; ++round) pool.parallelFor(4, [&](dse::Index i, int) { total.fetch_add(i + 1); });
  EXPECT_EQ(total.load(), 2000L * 10);
}

TEST(ThreadPool, RethrowsTheTaskException) {
  dse::ThreadPool pool(2);
  EXPECT_THROW(pool.parallelFor(100,
                                [](dse::Index i, int) {
                                  if (i == 37) throw dse::NumericalError("task 37 failed");
                                }),
               dse::NumericalError);
  // Still usable afterwards.
  std::atomic<int> n{0};
  pool.parallelFor(10, [&](dse::Index, int) { ++n; });
  EXPECT_EQ(n.load(), 10);
}

TEST(ThreadPool, NestedCallsRunInline) {
  dse::ThreadPool pool(2);
  std::atomic<int> n{0};
  pool.parallelFor(4, [&](dse::Index, int) { pool.parallelFor(5, [&](dse::Index, int) { ++n; }); });
  EXPECT_EQ(n.load(), 20);
}

TEST(ThreadPool, RejectsZeroThreads) { EXPECT_THROW(dse::ThreadPool(0), dse::InvalidArgument); }

}  // namespace
