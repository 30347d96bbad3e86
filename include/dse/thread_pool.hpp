#pragma once
// A small persistent thread pool for dse's batched hot paths.
//
// `parallelFor(n, task)` runs task(i, worker) for every i in [0, n) and returns when all are done;
// the calling thread takes part, so a pool of one thread runs everything inline. Work is split by
// the caller into index ranges whose boundaries depend only on the problem size, never on the
// number of threads, so results are bit-identical for any thread count. `worker` in
// [0, numThreads()) identifies the executing thread, for per-thread scratch.
//
// The first exception thrown by a task is rethrown in the caller after all tasks have stopped.
// Nested calls from inside a task run inline (no oversubscription, no deadlock).
//
// Tasks go to whichever thread is free (TaskSchedule::kDynamic), or in contiguous blocks, thread w
// running tasks [w n / threads, (w + 1) n / threads) (TaskSchedule::kContiguous, for tasks of equal
// cost): successive passes over one index range then run each part on the same thread, and its
// data stay in that core's cache, where a pass that read what the other core had just written was
// much slower (docs/design.md, "Determinism independent of the thread count").
//
// Hand-offs spin briefly (detail::spinUntil) before they block: a training step makes six
// parallelFor calls back to back, and a futex wake-up is slow in a VM (same section).
//
// The default pool has DSE_NUM_THREADS threads if that environment variable is a positive integer,
// otherwise std::thread::hardware_concurrency(). Library code runs on currentThreadPool(): the pool
// of the innermost ThreadPoolScope on this thread, else the default. Every entry point that accepts
// a pool (SamplerOptions::pool, ComposedMmdObjective::setPool, DdpmTrainerOptions::pool, ...) opens
// a scope, so the pool reaches everything the call does (models, FK, MMD), not only its own loop.

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <cstdlib>
#include <exception>
#include <functional>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

#include "dse/batch.hpp"
#include "dse/error.hpp"

namespace dse {

namespace detail {
inline void cpuRelax() {
#if defined(__x86_64__) || defined(__i386__)
  __builtin_ia32_pause();
#elif defined(__aarch64__)
  asm volatile("yield");
#endif
}

// True as soon as ready() is; false after about 50 us without it, when the caller should block.
// Yields now and then, so that a spinning thread gives way on an oversubscribed machine.
template <class Ready>
bool spinUntil(const Ready& ready) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::microseconds(50);
  for (unsigned i = 1;; ++i) {
    if (ready()) return true;
    cpuRelax();
    if (i % 64 == 0) {
      if (std::chrono::steady_clock::now() > deadline) return false;
      std::this_thread::yield();
    }
  }
}
}  // namespace detail

enum class TaskSchedule { kDynamic, kContiguous };

class ThreadPool {
 public:
  explicit ThreadPool(int num_threads) {
    if (num_threads < 1)
      throw InvalidArgument(formatMessage("ThreadPool: num_threads must be >= 1, got ", num_threads));
    workers_.reserve(static_cast<std::size_t>(num_threads - 1));
    for (int w = 1; w < num_threads; ++w) workers_.emplace_back([this, w] { workerLoop(w); });
  }

  ThreadPool(const ThreadPool&) = delete;
  ThreadPool& operator=(const ThreadPool&) = delete;

  ~ThreadPool() {
    {
      std::lock_guard lock(mutex_);
      stopping_.store(true, std::memory_order_release);
    }
    wake_.notify_all();
    for (auto& t : workers_) t.join();
  }

  [[nodiscard]] int numThreads() const { return static_cast<int>(workers_.size()) + 1; }
  // parallelFor calls handed to the workers so far (inline runs are not counted): lets a test
  // prove which pool a computation ran on.
  [[nodiscard]] std::uint64_t numDispatches() const { return dispatches_.load(std::memory_order_relaxed); }

  template <class Task>
  void parallelFor(Index n, Task&& task, TaskSchedule schedule = TaskSchedule::kDynamic) {
    if (n <= 0) return;
    if (workers_.empty() || n == 1 || inside_task_) {
      // A pool of one thread has worker 0 alone, even inside another pool's task.
      const int worker = workers_.empty() ? 0 : currentWorker();
      for (Index i = 0; i < n; ++i) task(i, worker);
      return;
    }
    std::lock_guard run_lock(run_mutex_);  // one parallelFor at a time per pool
    dispatches_.fetch_add(1, std::memory_order_relaxed);
    std::function<void(Index, int)> body = std::ref(task);
    {
      std::lock_guard lock(mutex_);
      body_ = &body;
      size_ = n;
      schedule_ = schedule;
      next_.store(0);
      pending_.store(static_cast<int>(workers_.size()));
      error_ = nullptr;
      // Publishes the fields above to a worker that sees the new generation without the lock.
      generation_.store(generation_.load(std::memory_order_relaxed) + 1, std::memory_order_release);
    }
    wake_.notify_all();
    drain(0);
    const auto all_done = [this] { return pending_.load(std::memory_order_acquire) == 0; };
    if (!detail::spinUntil(all_done)) {
      std::unique_lock lock(mutex_);
      done_.wait(lock, all_done);
    }
    std::lock_guard lock(mutex_);
    body_ = nullptr;
    if (error_) std::rethrow_exception(std::exchange(error_, nullptr));
  }

 private:
  static int& currentWorkerSlot() {
    thread_local int worker = 0;
    return worker;
  }
  static int currentWorker() { return currentWorkerSlot(); }

  void drain(int worker) {
    inside_task_ = true;
    currentWorkerSlot() = worker;
    // Dynamic: next_ hands out the tasks. Contiguous: this thread runs its block, and next_ = size_
    // only says that a task has failed.
    const bool contiguous = schedule_ == TaskSchedule::kContiguous;
    const auto threads = static_cast<Index>(numThreads());
    Index block = contiguous ? worker * size_ / threads : 0;
    const Index block_end = contiguous ? (worker + 1) * size_ / threads : size_;
    for (;;) {
      const Index i = contiguous ? block++ : next_.fetch_add(1);
      if (i >= block_end || (contiguous && next_.load(std::memory_order_relaxed) >= size_)) break;
      try {
        (*body_)(i, worker);
      } catch (...) {
        std::lock_guard lock(mutex_);
        if (!error_) error_ = std::current_exception();
        next_.store(size_);  // stop handing out work
      }
    }
    inside_task_ = false;
  }

  void workerLoop(int worker) {
    std::uint64_t seen = 0;
    const auto ready = [&] {
      return stopping_.load(std::memory_order_acquire) || generation_.load(std::memory_order_acquire) != seen;
    };
    for (;;) {
      if (!detail::spinUntil(ready)) {
        std::unique_lock lock(mutex_);
        wake_.wait(lock, ready);
      }
      if (stopping_.load(std::memory_order_acquire)) return;
      // The next generation cannot start before this worker has counted itself out of this one.
      seen = generation_.load(std::memory_order_acquire);
      drain(worker);
      if (pending_.fetch_sub(1, std::memory_order_acq_rel) == 1) {
        std::lock_guard lock(mutex_);  // the caller checks pending_ under it before it waits
        done_.notify_one();
      }
    }
  }

  static inline thread_local bool inside_task_ = false;

  std::vector<std::thread> workers_;
  std::mutex run_mutex_;
  std::mutex mutex_;
  std::condition_variable wake_;
  std::condition_variable done_;
  std::function<void(Index, int)>* body_ = nullptr;
  Index size_ = 0;
  TaskSchedule schedule_ = TaskSchedule::kDynamic;
  std::atomic<Index> next_{0};
  std::atomic<int> pending_{0};
  std::atomic<std::uint64_t> generation_{0};
  std::atomic<bool> stopping_{false};
  std::exception_ptr error_;
  std::atomic<std::uint64_t> dispatches_{0};
};

namespace detail {
inline int defaultThreadCount() {
  if (const char* env = std::getenv("DSE_NUM_THREADS")) {
    char* end = nullptr;
    const long n = std::strtol(env, &end, 10);
    if (end != env && *end == '\0' && n > 0 && n <= 1024) return static_cast<int>(n);
  }
  const unsigned hw = std::thread::hardware_concurrency();
  return hw == 0 ? 1 : static_cast<int>(hw);
}
inline std::unique_ptr<ThreadPool>& defaultPoolSlot() {
  static std::unique_ptr<ThreadPool> pool = std::make_unique<ThreadPool>(defaultThreadCount());
  return pool;
}
}  // namespace detail

// The process-wide pool used by dse when no pool is passed explicitly.
inline ThreadPool& defaultThreadPool() { return *detail::defaultPoolSlot(); }

namespace detail {
inline ThreadPool*& scopedPoolSlot() {
  thread_local ThreadPool* pool = nullptr;
  return pool;
}
}  // namespace detail

// The pool dse computations started on this thread run on.
inline ThreadPool& currentThreadPool() {
  ThreadPool* scoped = detail::scopedPoolSlot();
  return scoped ? *scoped : defaultThreadPool();
}

// Makes `pool` the current pool of this thread until the scope ends (nullptr: keeps the current
// one). Scopes nest; the pool must outlive the scope.
class ThreadPoolScope {
 public:
  explicit ThreadPoolScope(ThreadPool* pool) : previous_(detail::scopedPoolSlot()) {
    if (pool) detail::scopedPoolSlot() = pool;
  }
  ThreadPoolScope(const ThreadPoolScope&) = delete;
  ThreadPoolScope& operator=(const ThreadPoolScope&) = delete;
  ~ThreadPoolScope() { detail::scopedPoolSlot() = previous_; }

 private:
  ThreadPool* previous_;
};

// A pool of one thread, shared: it never dispatches, so any thread may run on it at once. Under a
// ThreadPoolScope of it, a computation runs on the calling thread alone.
inline ThreadPool& serialThreadPool() {
  static ThreadPool serial(1);
  return serial;
}

// Replaces the default pool with one of `num_threads` threads. Not thread-safe: call it while no
// dse computation is running (at start-up, or between runs in a test).
inline void setNumThreads(int num_threads) { detail::defaultPoolSlot() = std::make_unique<ThreadPool>(num_threads); }

}  // namespace dse
