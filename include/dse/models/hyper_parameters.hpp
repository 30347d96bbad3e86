#pragma once
// A denoiser's architecture as its list of named integer hyper-parameters: the range checks, the
// inverse of hyperParameters() and the printed form that every architecture struct shares.
// Architectures are found by A::kTag, A::kFieldNames and a.hyperParameters().
//
// An architecture A is an aggregate of Index fields with
//   A::kFieldNames            the fields' names, in declaration order (= hyperParameters() order)
//   a.hyperParameters()       the fields' values in that order
//   a.validate()              InvalidArgument naming the first field outside its domain
// The policy file stores the list (dse/persistence/policy_file.hpp).

#include <array>
#include <cstddef>
#include <cstdint>
#include <ostream>
#include <span>
#include <string_view>
#include <utility>

#include "dse/batch.hpp"
#include "dse/error.hpp"

namespace dse {

// A hyper-parameter's domain [lo, hi].
struct HyperParameterRange {
  Index lo = 0, hi = 0;
};

namespace detail {

// InvalidArgument "<who>: <name> = <value> is outside [lo, hi]" for the first value outside its
// range; names, values and ranges in the same order.
template <std::size_t N>
void checkHyperParameterRanges(std::string_view who, const std::array<std::string_view, N>& names,
                               std::span<const std::int64_t> values, const std::array<HyperParameterRange, N>& ranges) {
  for (std::size_t i = 0; i < N; ++i)
    if (values[i] < ranges[i].lo || values[i] > ranges[i].hi)
      throw InvalidArgument(
          formatMessage(who, ": ", names[i], " = ", values[i], " is outside [", ranges[i].lo, ", ", ranges[i].hi, "]"));
}

// InvalidArgument "<who>: <name> = <value> is not even" for an odd value.
inline void checkEvenHyperParameter(std::string_view who, std::string_view name, Index value) {
  if (value % 2 != 0) throw InvalidArgument(formatMessage(who, ": ", name, " = ", value, " is not even"));
}

}  // namespace detail

// The architecture whose hyperParameters() are `values`; InvalidArgument for a wrong count or an
// invalid value. `who` names the architecture in the message.
template <class A>
A architectureFromHyperParameters(std::string_view who, std::span<const std::int64_t> values) {
  constexpr std::size_t kCount = A::kFieldNames.size();
  if (values.size() != kCount)
    throw InvalidArgument(formatMessage(who, ": expected ", kCount, " hyper-parameters, got ", values.size()));
  A a = [&]<std::size_t... I>(std::index_sequence<I...>) { return A{values[I]...}; }
  (std::make_index_sequence<kCount>{});
  a.validate();
  return a;
}

// An architecture prints as "tag(name value, name value, ...)", e.g. "mlp(action_dim 14,
// observation_dim 7, ...)", with A::kTag its policy-file tag.
template <class A>
requires requires(const A& a) {
  A::kTag;
  A::kFieldNames;
  a.hyperParameters();
}
std::ostream& operator<<(std::ostream& os, const A& a) {
  const auto values = a.hyperParameters();
  os << A::kTag << "(";
  for (std::size_t i = 0; i < A::kFieldNames.size(); ++i)
    os << (i > 0 ? ", " : "") << A::kFieldNames[i] << " " << values[i];
  return os << ")";
}

}  // namespace dse
