#pragma once
// Property checks for score models that declare their horizon (DeclaresHorizon,
// dse/diffusion/score_model_declarations.hpp), the ones dse runs on its own models, for users to
// run on theirs. Returns a gtest AssertionResult:
//
//   EXPECT_TRUE(dse::testing::declaresHorizonPropertiesHold(dit));
//
//   horizonIsPositive        horizon() >= 1, the same on every call, and what declaredHorizon reads
//   horizonMatchesActionDim  a row is whole waypoints: actionDim() = horizon() * dof; for a model
//                            that also declares a temporal basis, the basis is of horizon()
//                            waypoints and actionDim() = numCoefficients() * dof; for a model that
//                            declares a normaliser, its dimension is that dof
//
// DiffusionPolicy and the compositions compare declared horizons to decide whether members and
// policies describe the same trajectories, so a horizon that does not divide the row passes the
// wrong shape on. Requires GoogleTest (link GTest::gtest).

#include <gtest/gtest.h>

#include "dse/batch.hpp"
#include "dse/data/normalizer.hpp"
#include "dse/data/temporal_basis.hpp"
#include "dse/diffusion/score_model.hpp"
#include "dse/diffusion/score_model_declarations.hpp"
#include "dse/testing/property_check.hpp"

namespace dse::testing {

namespace detail {
template <class M>
concept ModelDeclaringHorizon = DeclaresHorizon<M> && ScoreModel<M>;
}  // namespace detail

// horizon() >= 1, two calls agree, and declaredHorizon(model) reads it.
template <DeclaresHorizon M>
::testing::AssertionResult horizonIsPositive(const M& model) {
  return detail::guarded("horizonIsPositive", [&]() -> ::testing::AssertionResult {
    const Index h = static_cast<Index>(model.horizon());
    if (h < 1) return ::testing::AssertionFailure() << "horizonIsPositive: horizon() is " << h << ", expected >= 1";
    if (const Index again = static_cast<Index>(model.horizon()); again != h)
      return ::testing::AssertionFailure() << "horizonIsPositive: horizon() is " << h << ", then " << again;
    if (const Index read = declaredHorizon(model); read != h)
      return ::testing::AssertionFailure()
             << "horizonIsPositive: declaredHorizon reads " << read << " for horizon() " << h;
    return ::testing::AssertionSuccess();
  });
}

// actionDim() is steps * dof with steps = horizon(), or the declared basis' coefficients when the
// basis is of horizon() waypoints; a declared normaliser has dof entries.
template <detail::ModelDeclaringHorizon M>
::testing::AssertionResult horizonMatchesActionDim(const M& model) {
  return detail::guarded("horizonMatchesActionDim", [&]() -> ::testing::AssertionResult {
    const auto fail = [] { return ::testing::AssertionFailure() << "horizonMatchesActionDim: "; };
    const Index h = static_cast<Index>(model.horizon()), d = static_cast<Index>(model.actionDim());
    Index steps = h;
    if (const TemporalBasis* basis = declaredBasis(model)) {
      if (basis->horizon() != h)
        return fail() << "the declared basis is of " << basis->horizon() << " waypoints, horizon() is " << h;
      steps = basis->numCoefficients();
    }
    if (steps < 1 || d % steps != 0 || d / steps < 1)
      return fail() << "actionDim() " << d << " is not a whole number >= 1 of entries per "
                    << (steps == h ? "waypoint" : "coefficient") << " for " << steps
                    << (steps == h ? " waypoints" : " coefficients");
    if (const Normalizer* normalizer = declaredNormalizer(model); normalizer && normalizer->dim() != d / steps)
      return fail() << "the declared normaliser has " << normalizer->dim() << " entries for " << d / steps
                    << " joints (actionDim() " << d << " over " << steps << ")";
    return ::testing::AssertionSuccess();
  });
}

// Both properties.
template <detail::ModelDeclaringHorizon M>
::testing::AssertionResult declaresHorizonPropertiesHold(const M& model) {
  if (auto r = horizonIsPositive(model); !r) return r;
  return horizonMatchesActionDim(model);
}

}  // namespace dse::testing
