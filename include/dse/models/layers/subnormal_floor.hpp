#pragma once
// The floor below which dse's activations and softmax hold their input (dse/models/layers/silu.hpp,
// mish.hpp, multi_head_attention.hpp): -80 in float, -700 in double. Their results there are tiny
// normal numbers instead of subnormals, which x86 processes far more slowly, and e^floor is still a
// normal number in both types.

#include <type_traits>

namespace dse {

template <class Scalar>
inline constexpr Scalar kSubnormalFloor = std::is_same_v<Scalar, float> ? Scalar(-80) : Scalar(-700);

}  // namespace dse
