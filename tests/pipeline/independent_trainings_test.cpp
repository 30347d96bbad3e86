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

// A training's `then` runs on its thread as soon as it has trained, while another still trains,
// and never two at once.
TEST(IndependentTrainings, EachThenRunsOnItsTrainingsThreadAsItEndsOneAtATime) {
  dse::ThreadPool pool(2);
  const dse::ThreadPoolScope scope(&pool);
  std::atomic<bool> short_one_stored{false};
  std::atomic<int> inside{0}, overlaps{0}, wrong_thread{0};
  bool long_one_saw_the_store = false;
  std::thread::id short_thread, long_thread;
  const auto then = [&](const std::thread::id& trained_on, bool is_short) {
    if (inside.fetch_add(1) != 0) ++overlaps;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    if (std::this_thread::get_id() != trained_on) ++wrong_thread;
    if (is_short) short_one_stored = true;
    inside.fetch_sub(1);
  };
  dse::IndependentTrainings trainings;
  trainings.add(
      2.0,
      [&] {
        long_thread = std::this_thread::get_id();
        const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(20);
        while (!short_one_stored.load() && std::chrono::steady_clock::now() < give_up) std::this_thread::yield();
        long_one_saw_the_store = short_one_stored.load();
      },
      [&] { then(long_thread, false); });
  trainings.add(
      1.0, [&] { short_thread = std::this_thread::get_id(); }, [&] { then(short_thread, true); });
  trainings.run();
  EXPECT_TRUE(long_one_saw_the_store) << "the short training's then() waited for the long training";
  EXPECT_TRUE(short_one_stored.load());
  EXPECT_NE(short_thread, long_thread);
  EXPECT_EQ(wrong_thread.load(), 0);
  EXPECT_EQ(overlaps.load(), 0);
}

// The `then`s of trainings that end together still run one at a time.
TEST(IndependentTrainings, ThensOfTrainingsThatEndTogetherRunOneAtATime) {
  dse::ThreadPool pool(2);
  const dse::ThreadPoolScope scope(&pool);
  std::atomic<int> inside{0}, overlaps{0}, ran{0};
  dse::IndependentTrainings trainings;
  for (int t = 0; t < 6; ++t)
    trainings.add(
        1.0, [] {},
        [&] {
          if (inside.fetch_add(1) != 0) ++overlaps;
          std::this_thread::sleep_for(std::chrono::milliseconds(5));
          inside.fetch_sub(1);
          ++ran;
        });
  trainings.run();
  EXPECT_EQ(ran.load(), 6);
  EXPECT_EQ(overlaps.load(), 0);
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
