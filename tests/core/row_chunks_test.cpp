// The one row-chunking rule: near-equal chunks whose bounds depend only on the sizes.
#include <gtest/gtest.h>

#include <atomic>
#include <vector>

#include "dse/diffusion/sampler.hpp"
#include "dse/row_chunks.hpp"
#include "dse/thread_pool.hpp"

namespace {

TEST(RowChunks, NearEqualChunksThatCoverEveryRowOnce) {
  for (const dse::Index rows : {1, 7, 32, 33, 50, 513, 10000})
    for (const dse::Index per_chunk : {1, 8, 32, 1000}) {
      const dse::RowChunks chunks = dse::RowChunks::of(rows, per_chunk);
      EXPECT_EQ(chunks.count, (rows + per_chunk - 1) / per_chunk) << rows << " / " << per_chunk;
      EXPECT_EQ(chunks.begin(0), 0);
      EXPECT_EQ(chunks.end(chunks.count - 1), rows);
      for (dse::Index c = 0; c < chunks.count; ++c) {
        EXPECT_EQ(chunks.end(c), c + 1 < chunks.count ? chunks.begin(c + 1) : rows);
        EXPECT_GE(chunks.size(c), rows / chunks.count);
        EXPECT_LE(chunks.size(c), rows / chunks.count + 1);
        EXPECT_LE(chunks.size(c), per_chunk);
      }
    }
}

TEST(RowChunks, CapAndDegenerateSizes) {
  EXPECT_EQ(dse::RowChunks::of(10000, 32, 64).count, 64);
  EXPECT_EQ(dse::RowChunks::of(0, 32).count, 1);
  EXPECT_EQ(dse::RowChunks::of(0, 32).size(0), 0);
  EXPECT_EQ(dse::RowChunks::of(5, 0).count, 5);     // a chunk size below 1 is taken as 1
  EXPECT_EQ(dse::RowChunks::of(5, 2, 0).count, 1);  // so is a cap below 1
}

TEST(RowChunks, SamplerOptionsUseTheRule) {
  const dse::SamplerOptions options;  // 32 rows per chunk, at most 64 chunks
  EXPECT_EQ(options.rowChunks(1).count, 1);
  EXPECT_EQ(options.rowChunks(32).count, 1);
  EXPECT_EQ(options.rowChunks(33).count, 2);
  EXPECT_EQ(options.rowChunks(10000).count, 64);
  EXPECT_EQ(dse::SamplerOptions{.rows_per_chunk = 8}.rowChunks(50).count, 7);
}

TEST(RowChunks, ForEachVisitsEveryChunkOnceOnAnyPool) {
  for (const int threads : {1, 2, 3}) {
    dse::ThreadPool pool(threads);
    const dse::ThreadPoolScope scope(&pool);
    const dse::RowChunks chunks = dse::RowChunks::of(100, 7);
    std::vector<std::atomic<int>> seen(100);
    dse::forEachRowChunk(chunks, [&](dse::Index c, dse::Index begin, dse::Index n, int worker) {
      EXPECT_EQ(begin, chunks.begin(c));
      EXPECT_EQ(n, chunks.size(c));
      EXPECT_GE(worker, 0);
      EXPECT_LT(worker, threads);
      for (dse::Index r = begin; r < begin + n; ++r) ++seen[static_cast<std::size_t>(r)];
    });
    for (const auto& s : seen) EXPECT_EQ(s.load(), 1) << threads << " threads";
  }
}

}  // namespace
