#pragma once
// Property checks for PersistentModels (dse/persistence/persistent_model.hpp), the ones dse runs on
// its own denoisers, for users to run on theirs. Each returns a gtest AssertionResult:
//
//   EXPECT_TRUE(dse::testing::persistentModelPropertiesHold(policy));   // a DiffusionPolicy<M>
//
//   architectureRoundTrips   Architecture::fromHyperParameters(a.hyperParameters()) == a, with the
//                            same integers; a.numParameters() is the model's; M(a) has the model's
//                            numParameters, actionDim and observationDim
//   policyFileRoundTrips     decodePolicy<M>(encodePolicy(policy)) (what savePolicy and loadPolicy
//                            write and read, dse/persistence/policy_file.hpp) has the same
//                            architecture, the parameters bit for bit, the same noise on a random
//                            batch bit for bit, and encodes to the same bytes
//
// The suite takes a policy because the file stores one: the model with its schedule, normaliser,
// basis and trajectory shape. Round trips run in memory.
// Requires GoogleTest (link GTest::gtest).

#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "dse/batch.hpp"
#include "dse/diffusion/noise_schedule.hpp"
#include "dse/models/diffusion_policy.hpp"
#include "dse/persistence/persistent_model.hpp"
#include "dse/persistence/policy_file.hpp"
#include "dse/rng.hpp"
#include "dse/testing/property_check.hpp"
#include "dse/testing/score_model_properties.hpp"

namespace dse::testing {

struct PersistentModelCheckOptions {
  Index batch = 4;         // rows of the random batch the loaded policy predicts on
  std::uint64_t seed = 0;  // of that batch
};

namespace detail {

inline std::string integers(const std::vector<std::int64_t>& values) {
  std::string out = "[";
  for (std::size_t i = 0; i < values.size(); ++i) out += (i ? ", " : "") + std::to_string(values[i]);
  return out + "]";
}

}  // namespace detail

// The model's architecture through its integers and back, and a model built from it.
template <PersistentModel M>
::testing::AssertionResult architectureRoundTrips(const M& model) {
  using Architecture = typename M::Architecture;
  return detail::guarded("architectureRoundTrips", [&]() -> ::testing::AssertionResult {
    const auto fail = [] { return ::testing::AssertionFailure() << "architectureRoundTrips: "; };
    const Architecture& a = model.architecture();
    const std::vector<std::int64_t> values = a.hyperParameters();
    const Architecture back = Architecture::fromHyperParameters(values);
    if (!(back == a))
      return fail() << "fromHyperParameters(" << detail::integers(values)
                    << ") is another architecture; its integers are " << detail::integers(back.hyperParameters());
    if (back.hyperParameters() != values)
      return fail() << "the integers " << detail::integers(values) << " come back as "
                    << detail::integers(back.hyperParameters());
    if (const Index p = a.numParameters(); p != model.numParameters())
      return fail() << "the architecture counts " << p << " parameters, the model has " << model.numParameters();
    const M built(back);
    if (built.numParameters() != model.numParameters() || built.actionDim() != model.actionDim() ||
        built.observationDim() != model.observationDim())
      return fail() << "a model built from the architecture has " << built.numParameters() << " parameters, actionDim "
                    << built.actionDim() << " and observationDim " << built.observationDim() << ", the model "
                    << model.numParameters() << ", " << model.actionDim() << " and " << model.observationDim();
    return ::testing::AssertionSuccess();
  });
}

// The policy through the policy file's bytes and back.
template <PersistentModel M, NoiseSchedule S>
::testing::AssertionResult policyFileRoundTrips(const DiffusionPolicy<M, S>& policy,
                                                const PersistentModelCheckOptions& options = {}) {
  using Scalar = typename M::Scalar;
  return detail::guarded("policyFileRoundTrips", [&]() -> ::testing::AssertionResult {
    const auto fail = [] { return ::testing::AssertionFailure() << "policyFileRoundTrips: "; };
    const std::string bytes = encodePolicy(policy);
    const DiffusionPolicy<M> loaded = decodePolicy<M>(bytes);
    if (!(loaded.model().architecture() == policy.model().architecture()))
      return fail() << "the loaded architecture is "
                    << detail::integers(loaded.model().architecture().hyperParameters()) << ", saved "
                    << detail::integers(policy.model().architecture().hyperParameters());
    const Vector<Scalar>& saved = policy.model().parameters();
    const Vector<Scalar>& read = loaded.model().parameters();
    if (read.size() != saved.size()) return fail() << read.size() << " parameters loaded, " << saved.size() << " saved";
    for (Index i = 0; i < saved.size(); ++i)
      if (std::memcmp(&read[i], &saved[i], sizeof(Scalar)) != 0)
        return fail() << "parameter " << i << " is " << detail::number(double(read[i])) << ", saved "
                      << detail::number(double(saved[i]));
    Rng rng(options.seed);
    const Batch<Scalar> a_t = detail::normalBatch<Scalar>(rng, options.batch, policy.actionDim(), 1.0);
    const Batch<Scalar> obs = detail::normalBatch<Scalar>(rng, options.batch, policy.observationDim(), 1.0);
    const int t = policy.numTrainSteps() / 2;
    if (auto r = detail::compareBatches("policyFileRoundTrips: the loaded policy's noise",
                                        detail::noise(loaded, a_t, t, obs), detail::noise(policy, a_t, t, obs), 0.0);
        !r)
      return r;
    if (const std::string again = encodePolicy(loaded); again != bytes)
      return fail() << "the loaded policy encodes to " << again.size() << " bytes that differ from the " << bytes.size()
                    << " it was read from";
    return ::testing::AssertionSuccess();
  });
}

// Both properties.
template <PersistentModel M, NoiseSchedule S>
::testing::AssertionResult persistentModelPropertiesHold(const DiffusionPolicy<M, S>& policy,
                                                         const PersistentModelCheckOptions& options = {}) {
  if (auto r = architectureRoundTrips(policy.model()); !r) return r;
  return policyFileRoundTrips(policy, options);
}

}  // namespace dse::testing
