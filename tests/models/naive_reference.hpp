#pragma once
// Checks a batched denoiser against an independent per-sample reference implementation (the DiT's
// and the conv U-Net's tests each write one, NaiveDit and NaiveUnet).
#include <algorithm>
#include <cmath>
#include <vector>

#include "dse/batch.hpp"

namespace dse::test {

// The largest |eps(i, j) - naive(a_i, t, o_i)_j| over every `stride`-th row, after
// model.predictNoise(a, t, o, eps, ws). Naive is callable as naive(const double* a_row, int t,
// const double* o_row) -> std::vector<double> of actionDim entries.
template <class Model, class Naive>
double worstAgainstNaive(const Model& model, Naive& naive, const Batch<double>& a, int t, const Batch<double>& o,
                         Batch<double>& eps, typename Model::Workspace& ws, Index stride) {
  model.predictNoise(a, t, o, eps, ws);
  double worst = 0.0;
  for (Index i = 0; i < a.rows(); i += stride) {
    const std::vector<double> ref = naive(a.row(i).data(), t, o.row(i).data());
    for (Index j = 0; j < eps.cols(); ++j)
      worst = std::max(worst, std::abs(eps(i, j) - ref[static_cast<std::size_t>(j)]));
  }
  return worst;
}

}  // namespace dse::test
