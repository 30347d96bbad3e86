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
// What a model may declare beyond the concept (its T, normaliser, basis, horizon), and how dse
// reads it: dse/diffusion/score_model_declarations.hpp.
#include <concepts>
#include <string>
#include <vector>

#include "dse/batch.hpp"
#include "dse/diffusion/score_model_declarations.hpp"
#include "dse/error.hpp"

namespace dse {

namespace detail {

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
