#pragma once
// Seeded standard-normal batches for the tests: entry k (row-major order) is scale * the k-th
// draw of dse::Rng(seed), cast to Scalar.

#include <cstdint>

#include "dse/batch.hpp"
#include "dse/rng.hpp"

namespace dse::test {

template <class Scalar = double>
Batch<Scalar> randomBatch(Index rows, Index cols, std::uint64_t seed, double scale = 1.0) {
  Rng rng(seed);
  Batch<Scalar> out(rows, cols);
  for (Index i = 0; i < out.size(); ++i) out.data()[i] = static_cast<Scalar>(scale * rng.normal());
  return out;
}

}  // namespace dse::test
