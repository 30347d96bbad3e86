#pragma once
// forEachParameterSegment: an element-wise pass over a parameter vector (Adam, the EMA, a model's
// setParameters) in segments of one length on currentThreadPool(), segment s on the same thread in
// every pass (TaskSchedule::kContiguous): a thread's share is worth a hand-off, and each pass then
// finds what the previous one wrote in its own core's cache. Element-wise, so the same bits on any
// pool.

#include "dse/batch.hpp"
#include "dse/row_chunks.hpp"
#include "dse/thread_pool.hpp"

namespace dse {

inline constexpr Index kParameterPassSegment = Index{1} << 15;

// body(begin, length) for every segment of [0, size).
template <class Body>
void forEachParameterSegment(Index size, Body&& body) {
  forEachRowChunk(
      RowChunks::of(size, kParameterPassSegment), [&](Index, Index begin, Index length, int) { body(begin, length); },
      TaskSchedule::kContiguous);
}

}  // namespace dse
