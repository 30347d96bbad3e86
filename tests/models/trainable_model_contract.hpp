#pragma once
// The argument contract every trainable denoiser shares (MLP and DiT alike): wrong shapes, steps
// outside [0, T), a backward pass without its forward, and parameters that are not finite or
// the wrong size are typed errors that leave the model unchanged. `model` observes 3 columns.

#include <gtest/gtest.h>

#include <limits>
#include <vector>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "random_batch.hpp"

namespace dse::test {

template <class Model>
void expectTrainableModelRejectsBadArguments(Model model) {
  const Index d = model.actionDim();
  typename Model::Workspace ws;
  const Batch<double> a = randomBatch<double>(4, d, 1), o = randomBatch<double>(4, 3, 2);
  Batch<double> eps(4, d);
  EXPECT_THROW(model.predictNoise(randomBatch<double>(4, d - 1, 1), 0, o, eps, ws), DimensionMismatch);
  EXPECT_THROW(model.predictNoise(a, 0, o.topRows(3), eps, ws), DimensionMismatch);
  EXPECT_THROW(model.predictNoise(a, 0, Batch<double>(0, 0), eps, ws), DimensionMismatch);
  EXPECT_THROW(model.predictNoise(a, -1, o, eps, ws), InvalidArgument);
  Batch<double> small(3, d);
  EXPECT_THROW(model.noiseVjp(a, 0, o, a, small, ws), DimensionMismatch);
  EXPECT_THROW(model.trainingForward(a, std::vector<int>(3, 0), o, eps, ws), DimensionMismatch);
  EXPECT_THROW(model.trainingForward(a, std::vector<int>{0, 1, -2, 3}, o, eps, ws), InvalidArgument);
  Vector<double> grad = Vector<double>::Zero(model.numParameters());
  EXPECT_THROW(model.trainingBackward(eps, grad, ws), InvalidArgument);  // no trainingForward yet
  model.trainingForward(a, std::vector<int>(4, 1), o, eps, ws);
  EXPECT_THROW(model.trainingBackward(eps.topRows(2), grad, ws), DimensionMismatch);
  Vector<double> short_grad(5);
  EXPECT_THROW(model.trainingBackward(eps, short_grad, ws), DimensionMismatch);

  const Vector<double> before = model.parameters();
  Vector<double> bad = before;
  bad[17] = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(model.setParameters(bad), InvalidArgument);
  EXPECT_THROW(model.setParameters(before.head(10)), DimensionMismatch);
  EXPECT_EQ(model.parameters(), before);
  Vector<double> huge = before;
  huge[3] = 1e300;
  model.setParameters(huge);
  EXPECT_THROW(static_cast<void>(model.template cast<float>()), InvalidArgument);  // 1e300 is inf in float
}

}  // namespace dse::test
