#pragma once
// What a score model may declare beyond the ScoreModel concept (dse/diffusion/score_model.hpp),
// none of it required, and how dse reads it. Each is a const member function.
//
// The T of the schedule a model was trained on: `int numTrainSteps() const`. Where it is declared,
// samplers and compositions check that every party agrees on T.
//
// The normaliser of its data, `const Normalizer& normalizer() const`
// (DiffusionPolicy does; type-erased wrappers and compositions forward it as
// `const Normalizer* declaredNormalizer() const`). Noise predictions in different normalised
// units must not be summed, so compositions and the weight search require every declared
// normaliser to be the same one. The same holds for the temporal basis a model's actions are
// coefficients of (dse/data/temporal_basis.hpp): `const TemporalBasis& basis() const`, forwarded
// as `const TemporalBasis* declaredBasis() const`.
//
// And a model that knows the trajectory shape it was built for declares `Index horizon() const`
// (the DiT's and the conv U-Net's tokens are waypoints); the MLP sees only a flat row.
// The functions below read each declaration, or report that there is none.

#include <concepts>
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

}  // namespace detail

// A model that knows the trajectory shape it was built for declares `Index horizon() const` (the
// DiT's tokens are waypoints); the MLP sees only a flat row and declares none.
template <class M>
concept DeclaresHorizon = requires(const M& model) {
  { model.horizon() } -> std::convertible_to<Index>;
};

// The model's horizon if it declares one, else 0 (unknown).
template <class M>
[[nodiscard]] Index declaredHorizon(const M& model) {
  if constexpr (DeclaresHorizon<M>)
    return static_cast<Index>(model.horizon());
  else
    return 0;
}

}  // namespace dse
