#pragma once
// Runs a computation with a fresh pool of a given size as the current pool (dse::ThreadPoolScope)
// and says whether the pool's workers took part: a thread-count test whose pool never ran anything
// would only compare a computation with itself. The default pool is left alone.

#include <utility>

#include "dse/thread_pool.hpp"

namespace dse::test {

template <class F>
auto onPool(int threads, F&& f, bool* dispatched = nullptr) {
  ThreadPool pool(threads);
  const ThreadPoolScope scope(&pool);
  auto result = std::forward<F>(f)();
  if (dispatched) *dispatched = pool.numDispatches() > 0;
  return result;
}

// A denoiser's predictNoise and noiseVjp (cotangent a) of one batch, on a fresh pool of `threads`.
template <class Model, class B>
void noiseAndVjpOnPool(int threads, const Model& model, const B& a, int t, const B& obs, B& eps, B& vjp,
                       typename Model::Workspace& ws, bool* dispatched = nullptr) {
  onPool(
      threads,
      [&] {
        model.predictNoise(a, t, obs, eps, ws);
        model.noiseVjp(a, t, obs, a, vjp, ws);
        return 0;
      },
      dispatched);
}

}  // namespace dse::test
