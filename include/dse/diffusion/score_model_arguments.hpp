#pragma once
// The argument contract of ScoreModel calls (dse/diffusion/score_model.hpp), checked in one place
// by dse's own models, compositions and samplers.
//
// For a batch of B rows:
//   a_t, eps, cotangent, grad   B x actionDim()
//   obs                         B x observationDim(); a model with observationDim() == 0 also
//                               accepts an empty (0 x 0) obs
//   t                           in [0, T) when the model declares its number of training steps T
// Violations throw DimensionMismatch (sizes) or InvalidArgument (t).
//
// A model may declare the T of the schedule it was trained on with `int numTrainSteps() const`.
// The concept does not require it; where it is declared, samplers and compositions check that
// every party agrees on T.
//
// Likewise a model may declare the normaliser of its data, `const Normalizer& normalizer() const`
// (DiffusionPolicy does; type-erased wrappers and compositions forward it as
// `const Normalizer* declaredNormalizer() const`). Noise predictions in different normalised
// units must not be summed, so compositions and the weight search require every declared
// normaliser to be the same one. The same holds for the temporal basis a model's actions are
// coefficients of (dse/data/temporal_basis.hpp): `const TemporalBasis& basis() const`, forwarded
// as `const TemporalBasis* declaredBasis() const`.

#include <concepts>
#include <string>
#include <vector>

#include "dse/batch.hpp"
#include "dse/data/normalizer.hpp"
#include "dse/data/temporal_basis.hpp"
#include "dse/error.hpp"

namespace dse {

// T of the model's training schedule if it declares one (m.numTrainSteps()), else 0 (unknown).
template <class M>
[[nodiscard]] int declaredTrainSteps(const M& model) {
  if constexpr (requires {
                  { model.numTrainSteps() } -> std::convertible_to<int>;
                })
    return static_cast<int>(model.numTrainSteps());
  else
    return 0;
}

// The normaliser the model declares (see above), or nullptr if it declares none.
template <class M>
[[nodiscard]] const Normalizer* declaredNormalizer(const M& model) {
  if constexpr (requires {
                  { model.declaredNormalizer() } -> std::convertible_to<const Normalizer*>;
                })
    return model.declaredNormalizer();
  else if constexpr (requires {
                       { model.normalizer() } -> std::convertible_to<const Normalizer&>;
                     })
    return &model.normalizer();
  else
    return nullptr;
}

// The temporal basis the model declares (see above), or nullptr if it declares none.
template <class M>
[[nodiscard]] const TemporalBasis* declaredBasis(const M& model) {
  if constexpr (requires {
                  { model.declaredBasis() } -> std::convertible_to<const TemporalBasis*>;
                })
    return model.declaredBasis();
  else if constexpr (requires {
                       { model.basis() } -> std::convertible_to<const TemporalBasis&>;
                     })
    return &model.basis();
  else
    return nullptr;
}

namespace detail {

// The one value the members declare (nullptr if none does); InvalidArgument (T::requireSame) if two
// differ. T is Normalizer or TemporalBasis.
template <class T>
const T* commonDeclared(const char* who, const std::vector<const T*>& declared) {
  const T* common = nullptr;
  std::size_t first = 0;
  for (std::size_t i = 0; i < declared.size(); ++i) {
    if (!declared[i]) continue;
    if (common)
      common->requireSame(*declared[i], formatMessage(who, ": member ", first, " and member ", i));
    else
      common = declared[i], first = i;
  }
  return common;
}

inline void checkObservations(const char* who, Index rows, Index observation_dim, Index obs_rows, Index obs_cols) {
  if (observation_dim == 0 && obs_rows == 0 && obs_cols == 0) return;
  if (obs_rows != rows || obs_cols != observation_dim)
    throw DimensionMismatch(formatMessage(who, ": obs is ", obs_rows, " x ", obs_cols, ", expected ", rows, " x ",
                                          observation_dim, " (batch rows x observationDim)"));
}

inline void checkBatch(const char* who, const char* name, Index rows, Index cols, Index expected_rows,
                       Index expected_cols) {
  if (rows != expected_rows || cols != expected_cols)
    throw DimensionMismatch(
        formatMessage(who, ": ", name, " is ", rows, " x ", cols, ", expected ", expected_rows, " x ", expected_cols));
}

inline void checkTrainStep(const char* who, int t, int num_train_steps) {
  if (t < 0 || (num_train_steps > 0 && t >= num_train_steps))
    throw InvalidArgument(formatMessage(who, ": diffusion step t = ", t, " is outside [0, ",
                                        num_train_steps > 0 ? formatMessage(num_train_steps) : std::string("T"), ")"));
}

// a_t: B x action_dim; obs as above; eps: B x action_dim.
template <class A, class O, class E>
void checkNoiseCall(const char* who, Index action_dim, Index observation_dim, int t, int num_train_steps, const A& a_t,
                    const O& obs, const E& eps) {
  checkTrainStep(who, t, num_train_steps);
  if (a_t.cols() != action_dim)
    throw DimensionMismatch(
        formatMessage(who, ": a_t has ", a_t.cols(), " columns, expected actionDim = ", action_dim));
  checkObservations(who, a_t.rows(), observation_dim, obs.rows(), obs.cols());
  checkBatch(who, "eps", eps.rows(), eps.cols(), a_t.rows(), action_dim);
}

template <class A, class O, class C, class G>
void checkVjpCall(const char* who, Index action_dim, Index observation_dim, int t, int num_train_steps, const A& a_t,
                  const O& obs, const C& cotangent, const G& grad) {
  checkNoiseCall(who, action_dim, observation_dim, t, num_train_steps, a_t, obs, grad);
  checkBatch(who, "cotangent", cotangent.rows(), cotangent.cols(), a_t.rows(), action_dim);
}

// An energy call (dse/diffusion/energy_score_model.hpp): a noise call's checks, one energy per row.
template <class A, class O>
void checkEnergyCall(const char* who, Index action_dim, Index observation_dim, int t, int num_train_steps, const A& a_t,
                     const O& obs, Index energies) {
  checkTrainStep(who, t, num_train_steps);
  if (a_t.cols() != action_dim)
    throw DimensionMismatch(
        formatMessage(who, ": a_t has ", a_t.cols(), " columns, expected actionDim = ", action_dim));
  checkObservations(who, a_t.rows(), observation_dim, obs.rows(), obs.cols());
  if (energies != a_t.rows())
    throw DimensionMismatch(formatMessage(who, ": ", energies, " energies for ", a_t.rows(), " rows"));
}

}  // namespace detail
}  // namespace dse
