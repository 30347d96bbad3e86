#pragma once
// The PersistentModel concept: a model the policy file (dse/persistence/policy_file.hpp) can hold,
// a TrainableModel in float or double whose architecture round-trips through a list of integers
// and is enough to construct the model.

#include <concepts>
#include <cstdint>
#include <span>
#include <string_view>
#include <vector>

#include "dse/batch.hpp"
#include "dse/training/trainable_model.hpp"

namespace dse {

template <class S>
concept FloatOrDouble = std::same_as<S, float> || std::same_as<S, double>;

template <class M>
concept PersistentModel = TrainableModel<M> && FloatOrDouble<typename M::Scalar> &&
    std::constructible_from<M, const typename M::Architecture&> &&
    requires(const typename M::Architecture& a, std::span<const std::int64_t> values) {
  { M::kArchitectureTag } -> std::convertible_to<std::string_view>;
  { a.hyperParameters() } -> std::convertible_to<std::vector<std::int64_t>>;
  { M::Architecture::fromHyperParameters(values) } -> std::convertible_to<typename M::Architecture>;
  { a.numParameters() } -> std::convertible_to<Index>;
};

}  // namespace dse
