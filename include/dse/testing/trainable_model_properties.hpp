#pragma once
// Property checks for TrainableModels (dse/training/trainable_model.hpp), the argument contract
// dse's denoisers share, for users to run on theirs. Returns a gtest AssertionResult:
//
//   EXPECT_TRUE(dse::testing::trainableModelRejectsBadArguments(model));   // model observes 3 columns
//
// Wrong shapes, steps outside [0, T), a backward pass without its forward, and parameters that are
// not finite or of the wrong size are typed errors (DimensionMismatch, InvalidArgument) that leave
// the model unchanged; a parameter out of float's range makes cast<float>() an InvalidArgument
// when the model offers cast. The model needs Scalar = double, a Workspace for predictNoise and
// noiseVjp that is also its TrainingWorkspace, and >= 18 parameters.
// Requires GoogleTest (link GTest::gtest).

#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/rng.hpp"
#include "dse/testing/property_check.hpp"
#include "dse/training/trainable_model.hpp"

namespace dse::testing {

namespace detail {

inline Batch<double> normalBatch(Index rows, Index cols, std::uint64_t seed) {
  Rng rng(seed);
  Batch<double> out(rows, cols);
  for (Index i = 0; i < out.size(); ++i) out.data()[i] = rng.normal();
  return out;
}

// Success if f() throws E; a failure naming `what` if it returns or throws anything else.
template <class E, class F>
::testing::AssertionResult throwsError(const std::string& what, F&& f) {
  try {
    f();
  } catch (const E&) {
    return ::testing::AssertionSuccess();
  } catch (const std::exception& e) {
    return ::testing::AssertionFailure() << what << ": threw another error: " << e.what();
  }
  return ::testing::AssertionFailure() << what << ": no error";
}

}  // namespace detail

template <TrainableModel Model>
::testing::AssertionResult trainableModelRejectsBadArguments(Model model) {
  using detail::throwsError;
  const Index d = model.actionDim();
  typename Model::Workspace ws;
  const Batch<double> a = detail::normalBatch(4, d, 1), o = detail::normalBatch(4, 3, 2);
  Batch<double> eps(4, d), small(3, d);
  Vector<double> grad = Vector<double>::Zero(model.numParameters()), short_grad(5);
  const std::vector<::testing::AssertionResult> before_forward{
      throwsError<DimensionMismatch>("predictNoise with actions one column short",
                                     [&] { model.predictNoise(detail::normalBatch(4, d - 1, 1), 0, o, eps, ws); }),
      throwsError<DimensionMismatch>("predictNoise with 3 observation rows for 4 actions",
                                     [&] { model.predictNoise(a, 0, o.topRows(3), eps, ws); }),
      throwsError<DimensionMismatch>("predictNoise without observations",
                                     [&] { model.predictNoise(a, 0, Batch<double>(0, 0), eps, ws); }),
      throwsError<InvalidArgument>("predictNoise at t = -1", [&] { model.predictNoise(a, -1, o, eps, ws); }),
      throwsError<DimensionMismatch>("noiseVjp into 3 rows for 4", [&] { model.noiseVjp(a, 0, o, a, small, ws); }),
      throwsError<DimensionMismatch>("trainingForward with 3 steps for 4 rows",
                                     [&] { model.trainingForward(a, std::vector<int>(3, 0), o, eps, ws); }),
      throwsError<InvalidArgument>("trainingForward at t = -2",
                                   [&] {
                                     model.trainingForward(a, std::vector<int>{0, 1, -2, 3}, o, eps, ws);
                                   }),
      throwsError<InvalidArgument>("trainingBackward before trainingForward",
                                   [&] { model.trainingBackward(eps, grad, ws); })};
  for (const ::testing::AssertionResult& r : before_forward)
    if (!r) return r;
  if (::testing::AssertionResult r = ::dse::testing::detail::guarded("trainingForward",
                                                                     [&] {
                                                                       model.trainingForward(a, std::vector<int>(4, 1),
                                                                                             o, eps, ws);
                                                                       return ::testing::AssertionSuccess();
                                                                     });
      !r)
    return r;
  const std::vector<::testing::AssertionResult> after_forward{
      throwsError<DimensionMismatch>("trainingBackward with 2 rows for 4",
                                     [&] { model.trainingBackward(eps.topRows(2), grad, ws); }),
      throwsError<DimensionMismatch>("trainingBackward into 5 gradient entries",
                                     [&] { model.trainingBackward(eps, short_grad, ws); })};
  for (const ::testing::AssertionResult& r : after_forward)
    if (!r) return r;

  const Vector<double> parameters = model.parameters();
  Vector<double> nan = parameters;
  nan[17] = std::numeric_limits<double>::quiet_NaN();
  if (auto r = throwsError<InvalidArgument>("setParameters with a NaN", [&] { model.setParameters(nan); }); !r)
    return r;
  if (auto r = throwsError<DimensionMismatch>("setParameters with 10 entries",
                                              [&] { model.setParameters(parameters.head(10)); });
      !r)
    return r;
  if (model.parameters() != parameters)
    return ::testing::AssertionFailure() << "a rejected setParameters changed the parameters";
  if constexpr (requires { model.template cast<float>(); }) {
    Vector<double> huge = parameters;
    huge[3] = 1e300;
    model.setParameters(huge);
    if (auto r = throwsError<InvalidArgument>("cast<float>() of a parameter of 1e300",
                                              [&] { static_cast<void>(model.template cast<float>()); });
        !r)
      return r;
  }
  return ::testing::AssertionSuccess();
}

}  // namespace dse::testing
