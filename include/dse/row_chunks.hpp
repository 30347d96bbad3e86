#pragma once
// How dse cuts a batch's rows into chunks for the thread pool: the one rule every hot path uses.
//
// `RowChunks::of(rows, rows_per_chunk)` makes ceil(rows / rows_per_chunk) near-equal chunks (at
// most `max_chunks`); chunk c covers rows [begin(c), end(c)). The bounds depend only on the sizes,
// never on the number of threads, so whatever a chunk computes (and any reduction over chunks in
// chunk order) is bit-identical on every pool.

#include <algorithm>
#include <limits>

#include "dse/batch.hpp"
#include "dse/thread_pool.hpp"

namespace dse {

struct RowChunks {
  Index rows = 0;
  Index count = 1;

  [[nodiscard]] static RowChunks of(Index rows, Index rows_per_chunk,
                                    Index max_chunks = std::numeric_limits<Index>::max()) {
    const Index per_chunk = std::max<Index>(1, rows_per_chunk);
    const Index wanted = rows / per_chunk + (rows % per_chunk != 0 ? 1 : 0);
    return {std::max<Index>(0, rows), std::clamp<Index>(wanted, 1, std::max<Index>(1, max_chunks))};
  }

  [[nodiscard]] Index begin(Index c) const { return c * rows / count; }
  [[nodiscard]] Index end(Index c) const { return (c + 1) * rows / count; }
  [[nodiscard]] Index size(Index c) const { return end(c) - begin(c); }
};

// body(chunk, begin, size, worker) for every chunk, on currentThreadPool() (one chunk runs inline),
// the chunks handed out as `schedule` says (dse/thread_pool.hpp).
template <class Body>
void forEachRowChunk(const RowChunks& chunks, Body&& body, TaskSchedule schedule = TaskSchedule::kDynamic) {
  currentThreadPool().parallelFor(
      chunks.count, [&](Index c, int worker) { body(c, chunks.begin(c), chunks.size(c), worker); }, schedule);
}

}  // namespace dse
