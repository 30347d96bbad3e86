#pragma once
// IndependentTrainings: trainings that need nothing from one another, run side by side, one per
// thread of the current pool, the costliest first.
//
// Why: a few-shot cell's trainings are small (fine-tunes at batch 64 on a handful of
// demonstrations), and one such training split across both cores gains little; two of them side by
// side use both. Each training, started from inside a pool task, runs its own parallel passes inline
// on that task's thread (ThreadPool: nested calls run inline), and a training's result does not
// depend on the threads it runs on (DdpmTrainer), so the models are those of a serial run, bit for
// bit. A training must touch only its own outputs; what it shares with the others (a ModelCache it
// stores to, a log) it touches in its `then`, which runs on its thread as soon as it has trained,
// one `then` at a time: a model's files are written while the other core still trains.

#include <algorithm>
#include <functional>
#include <mutex>
#include <numeric>
#include <utility>
#include <vector>

#include "dse/batch.hpp"
#include "dse/thread_pool.hpp"

namespace dse {

class IndependentTrainings {
 public:
  // A training of `cost` (any one unit for all, e.g. steps x batch rows: it only orders them), run by
  // train(), which writes its model where the caller will read it after run(); then(), if given,
  // right after it.
  void add(double cost, std::function<void()> train, std::function<void()> then = {}) {
    trainings_.push_back({cost, std::move(train), std::move(then)});
  }

  [[nodiscard]] bool empty() const { return trainings_.empty(); }
  [[nodiscard]] std::size_t size() const { return trainings_.size(); }

  // Runs every training added, on the current pool (dynamic: a free thread takes the next), the
  // costliest first (ties in the order added), and forgets them. The first exception a training
  // throws is rethrown here once all have stopped.
  void run() {
    std::vector<std::size_t> order(trainings_.size());
    std::iota(order.begin(), order.end(), std::size_t{0});
    std::stable_sort(order.begin(), order.end(),
                     [&](std::size_t a, std::size_t b) { return trainings_[a].cost > trainings_[b].cost; });
    std::vector<Training> trainings = std::exchange(trainings_, {});
    std::mutex shared;
    currentThreadPool().parallelFor(static_cast<Index>(order.size()), [&](Index i, int /*worker*/) {
      const Training& t = trainings[order[static_cast<std::size_t>(i)]];
      t.train();
      if (!t.then) return;
      const std::lock_guard lock(shared);
      t.then();
    });
  }

 private:
  struct Training {
    double cost;
    std::function<void()> train, then;
  };
  std::vector<Training> trainings_;
};

}  // namespace dse
