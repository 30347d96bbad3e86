// IndependentTrainings: the costliest first, side by side on a pool of two, errors rethrown.
#include "dse/pipeline/independent_trainings.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <mutex>
#include <stdexcept>
#include <thread>
#include <vector>

namespace {

TEST(IndependentTrainings, RunsTheCostliestFirstAndTiesInTheOrderAdded) {
  dse::ThreadPool pool(1);
  const dse::ThreadPoolScope scope(&pool);
  std::vector<int> order;
  dse::IndependentTrainings trainings;
  trainings.add(1.0, [&] { order.push_back(0); });
  trainings.add(5.0, [&] { order.push_back(1); });
  trainings.add(1.0, [&] { order.push_back(2); });
  trainings.add(3.0, [&] { order.push_back(3); });
  ASSERT_EQ(trainings.size(), 4u);
  trainings.run();
  EXPECT_EQ(order, (std::vector<int>{1, 3, 0, 2}));
  EXPECT_TRUE(trainings.empty()) << "run() forgets what it ran";
  trainings.run();  // nothing left
  EXPECT_EQ(order.size(), 4u);
}

// On two threads two trainings run at once: each waits until the other has started.
TEST(IndependentTrainings, RunsSideBySideOnAPoolOfTwo) {
  dse::ThreadPool pool(2);
  const dse::ThreadPoolScope scope(&pool);
  std::atomic<int> started{0};
  std::mutex m;
  std::vector<std::thread::id> threads;
  const auto training = [&] {
    started.fetch_add(1);
    const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(20);
    while (started.load() < 2 && std::chrono::steady_clock::now() < give_up) std::this_thread::yield();
    const std::lock_guard lock(m);
    threads.push_back(std::this_thread::get_id());
  };
  dse::IndependentTrainings trainings;
  trainings.add(1.0, training);
  trainings.add(1.0, training);
  trainings.run();
  EXPECT_EQ(started.load(), 2);
  ASSERT_EQ(threads.size(), 2u);
  EXPECT_NE(threads[0], threads[1]);
}

// A training's own passes inside run() go inline: nothing is handed to the pool twice at once.
TEST(IndependentTrainings, ATrainingsOwnParallelPassesRunOnItsThread) {
  dse::ThreadPool pool(2);
  const dse::ThreadPoolScope scope(&pool);
  std::vector<std::vector<std::thread::id>> seen(2);
  dse::IndependentTrainings trainings;
  for (int t = 0; t < 2; ++t)
    trainings.add(1.0, [&, t] {
      std::vector<std::thread::id> ids(8);
      dse::currentThreadPool().parallelFor(8, [&](dse::Index i, int) { ids[i] = std::this_thread::get_id(); });
      seen[t] = ids;
    });
  const std::uint64_t before = pool.numDispatches();
  trainings.run();
  EXPECT_EQ(pool.numDispatches(), before + 1) << "only run() itself dispatched to the pool";
  for (const auto& ids : seen)
    for (const std::thread::id& id : ids) EXPECT_EQ(id, ids.front());
}

TEST(IndependentTrainings, RethrowsATrainingsErrorAfterAllHaveStopped) {
  dse::ThreadPool pool(2);
  const dse::ThreadPoolScope scope(&pool);
  std::atomic<int> finished{0};
  dse::IndependentTrainings trainings;
  trainings.add(2.0, [] { throw std::runtime_error("diverged"); });
  trainings.add(1.0, [&] { finished.fetch_add(1); });
  EXPECT_THROW(trainings.run(), std::runtime_error);
  EXPECT_LE(finished.load(), 1);
  EXPECT_TRUE(trainings.empty());
}

}  // namespace
