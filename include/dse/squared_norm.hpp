#pragma once
// The squared Euclidean norm of a contiguous array, accumulated in double: a loss, a gradient norm.
//
// Eigen's x.cast<double>().squaredNorm() is not vectorised (the cast changes the packet size), so
// it is one chain of dependent additions at the adder's latency, 4 cycles an entry: a quarter of a
// millisecond for a training step's 265 k gradient entries. Here the entries go round-robin into
// kLanes partial sums, which the compiler keeps in vector registers, combined pairwise at the end.
// The lanes are fixed, so the result does not depend on the instruction set or the thread.

#include <array>
#include <cstddef>

#include "dse/batch.hpp"

namespace dse {

template <class Scalar>
double squaredNormInDouble(const Scalar* x, Index n) {
  constexpr Index kLanes = 16;
  std::array<double, kLanes> lane{};
  Index i = 0;
  for (; i + kLanes <= n; i += kLanes)
    for (Index j = 0; j < kLanes; ++j) {
      const auto v = static_cast<double>(x[i + j]);
      lane[static_cast<std::size_t>(j)] += v * v;
    }
  for (Index j = 0; i < n; ++i, ++j) {
    const auto v = static_cast<double>(x[i]);
    lane[static_cast<std::size_t>(j)] += v * v;
  }
  for (Index width = kLanes / 2; width > 0; width /= 2)
    for (Index j = 0; j < width; ++j) lane[static_cast<std::size_t>(j)] += lane[static_cast<std::size_t>(j + width)];
  return lane[0];
}

}  // namespace dse
