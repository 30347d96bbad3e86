#include "dse/thread_pool.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <numeric>
#include <set>
#include <stdexcept>
#include <thread>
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

// Tiny dynamic and contiguous calls back to back, on more threads than cores, so that workers
// are often late: every task runs once, a contiguous call's on the thread of its block. Each
// call's tasks write to vectors of that call alone, gone when it returns: a worker still running
// an old call would be caught here (or by the sanitizers).
TEST(ThreadPool, BackToBackCallsOfBothSchedulesRunEachTaskOnce) {
  for (int threads : {2, 3, 8}) {
    dse::ThreadPool pool(threads);
    for (int round = 0; round < 3000; ++round) {
      const bool contiguous = round % 3 == 2;
      const dse::Index n = 1 + round % 7;
      std::vector<int> hits(static_cast<std::size_t>(n), 0), by(static_cast<std::size_t>(n), -1);
      pool.parallelFor(
          n,
          [&](dse::Index i, int worker) {
            ++hits[static_cast<std::size_t>(i)];
            by[static_cast<std::size_t>(i)] = worker;
          },
          contiguous ? dse::TaskSchedule::kContiguous : dse::TaskSchedule::kDynamic);
      for (dse::Index i = 0; i < n; ++i) {
        ASSERT_EQ(hits[static_cast<std::size_t>(i)], 1) << threads << " threads, round " << round;
        if (!contiguous || n == 1) continue;  // one task runs inline
        int owner = 0;                        // the thread whose block [w n / threads, (w + 1) n / threads) holds i
        while (i >= (owner + 1) * n / threads) ++owner;
        ASSERT_EQ(by[static_cast<std::size_t>(i)], owner) << threads << " threads, round " << round << ", task " << i;
      }
    }
  }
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

// TaskSchedule::kContiguous gives thread w the tasks [w n / threads, (w + 1) n / threads): passes
// over one range keep each part on one thread. A failing task stops the rest of its block and is
// rethrown.
TEST(ThreadPool, ContiguousScheduleGivesEachThreadItsBlock) {
  for (int threads : {1, 2, 3}) {
    dse::ThreadPool pool(threads);
    for (dse::Index n : {1, 2, 5, 17, 64}) {
      std::vector<std::atomic<int>> worker_of(static_cast<std::size_t>(n));
      for (auto& w : worker_of) w.store(-1);
      pool.parallelFor(
          n, [&](dse::Index i, int worker) { worker_of[static_cast<std::size_t>(i)].store(worker); },
          dse::TaskSchedule::kContiguous);
      for (int w = 0; w < threads; ++w)
        for (dse::Index i = w * n / threads; i < (w + 1) * n / threads; ++i) {
          const int expected = n == 1 ? 0 : w;  // a single task runs inline
          ASSERT_EQ(worker_of[static_cast<std::size_t>(i)].load(), expected) << threads << " " << n << " " << i;
        }
    }
  }
  dse::ThreadPool pool(2);
  std::atomic<int> ran{0};
  EXPECT_THROW(pool.parallelFor(
                   100,
                   [&](dse::Index i, int) {
                     ++ran;
                     if (i == 10) throw dse::NumericalError("task 10 failed");
                   },
                   dse::TaskSchedule::kContiguous),
               dse::NumericalError);
  EXPECT_LE(ran.load(), 61);  // the caller's block, 0 .. 49, stops after task 10; the worker runs 50 .. 99
  std::atomic<int> after{0};
  pool.parallelFor(
      10, [&](dse::Index, int) { ++after; }, dse::TaskSchedule::kContiguous);
  EXPECT_EQ(after.load(), 10);
}

TEST(ThreadPool, NestedCallsRunInline) {
  dse::ThreadPool pool(2);
  std::atomic<int> n{0};
  pool.parallelFor(4, [&](dse::Index, int) { pool.parallelFor(5, [&](dse::Index, int) { ++n; }); });
  EXPECT_EQ(n.load(), 20);
}

// The serial pool inside a task of a two-thread pool: everything on the task's thread, as worker 0
// of its one thread (the index of per-thread scratch sized by its numThreads()), never dispatched.
TEST(ThreadPool, TheSerialPoolRunsOnTheCallersThreadAsItsWorkerZero) {
  dse::ThreadPool pool(2);
  dse::ThreadPool& serial = dse::serialThreadPool();
  ASSERT_EQ(serial.numThreads(), 1);
  std::atomic<int> ran{0}, wrong_worker{0}, other_thread{0}, outer_workers{0};
  pool.parallelFor(
      2,
      [&](dse::Index, int outer) {
        outer_workers |= 1 << outer;
        const std::thread::id self = std::this_thread::get_id();
        const dse::ThreadPoolScope scope(&serial);
        dse::currentThreadPool().parallelFor(6, [&](dse::Index, int worker) {
          ++ran;
          if (worker != 0) ++wrong_worker;
          if (std::this_thread::get_id() != self) ++other_thread;
        });
      },
      dse::TaskSchedule::kContiguous);
  EXPECT_EQ(outer_workers.load(), 3) << "both threads of the outer pool ran a task";
  EXPECT_EQ(ran.load(), 12);
  EXPECT_EQ(wrong_worker.load(), 0);
  EXPECT_EQ(other_thread.load(), 0);
  EXPECT_EQ(serial.numDispatches(), 0u);
}

TEST(ThreadPool, RejectsZeroThreads) { EXPECT_THROW(dse::ThreadPool(0), dse::InvalidArgument); }

}  // namespace
