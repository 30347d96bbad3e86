#pragma once
// The bfloat16 pair products of PackedWeights<float, Eigen::bfloat16> (packed_weights.hpp): a tile
// of sums plus rows of X times panels of weights stored in pairs of consecutive k.
//
// The rule, vdpbf16ps's (AVX512_BF16): X's entries are rounded to the nearest bfloat16 (ties to
// even) and the weights were at packing; a subnormal input counts as zero; each product is exact in
// float; a pair's two products are added onto the sum odd k first, each sum rounded to nearest and
// flushed to zero when subnormal. Where the build targets AVX512_BF16 the instruction computes it
// (twice the multiply-adds of a float FMA per instruction); elsewhere a portable loop follows the
// same rule to the bit, so a policy samples the same on both (tests/models/layers/
// packed_weights_bf16_test.cpp runs in both builds).

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>

#include <Eigen/Core>

#include "dse/batch.hpp"

namespace dse::detail {

// x rounded to the nearest bfloat16 as vcvtne2ps2bf16 does it: subnormals count as zero.
inline std::uint16_t bfloat16Bits(float x) {
  if (std::fabs(x) < std::numeric_limits<float>::min()) x = std::copysign(0.0f, x);
  return Eigen::numext::bit_cast<std::uint16_t>(Eigen::bfloat16(x));
}

// A bfloat16's value, subnormals as zero (vdpbf16ps's inputs).
inline float bfloat16Value(std::uint16_t bits) {
  const float v = Eigen::numext::bit_cast<float>(static_cast<std::uint32_t>(bits) << 16);
  return std::fabs(v) < std::numeric_limits<float>::min() ? std::copysign(0.0f, v) : v;
}

// s + a b rounded to nearest, flushed to zero when subnormal (a b is exact in float).
inline float addProductFlushed(float s, float a, float b) {
  const float v = std::fma(a, b, s);
  return std::fabs(v) < std::numeric_limits<float>::min() ? std::copysign(0.0f, v) : v;
}

// acc[r][j] += rows r0 .. r0 + Rows of op's X (a PackedOperand<float, Eigen::bfloat16>), rounded
// to bfloat16, times panels panel .. panel + Panels of its pairs, k in pairs, odd k first: what
// vdpbf16ps computes, lane by lane. KB entries of each row are rounded at a time into a buffer on
// the stack that stays in L1.
template <int Rows, int Packets, int Panels, class Operand, class Packet>
void addPairProducts(const Operand& op, Index panel, Index r0, Packet (&acc)[Rows][Panels * Packets]) {
  constexpr int S = Eigen::internal::unpacket_traits<Packet>::size, width = Packets * S, P = Panels * Packets;
  constexpr Index KB = 256;
  const Index depth = op.weights->depth();
  const float* x = op.x + r0 * op.stride;
  const std::uint16_t* w[Panels];
  for (int q = 0; q < Panels; ++q) w[q] = reinterpret_cast<const std::uint16_t*>(op.weights->panel(panel + q));
  alignas(64) std::uint32_t pairs[Rows][KB / 2];
  for (Index k0 = 0; k0 < depth; k0 += KB) {
    const Index kb = std::min(KB, depth - k0), np = (kb + 1) / 2;
#if defined(__AVX512BF16__) && defined(EIGEN_VECTORIZE_AVX512)
    if constexpr (S == 16) {
      for (int r = 0; r < Rows; ++r)
        for (Index k = 0; k < kb; k += 32) {
          const Index n = std::min<Index>(32, kb - k);
          const __mmask16 lo = n >= 16 ? __mmask16(0xFFFF) : __mmask16((1u << n) - 1);
          const __mmask16 hi = n >= 32 ? __mmask16(0xFFFF) : n > 16 ? __mmask16((1u << (n - 16)) - 1) : __mmask16(0);
          const float* row = x + r * op.stride + k0 + k;
          const __m512bh v = _mm512_cvtne2ps_pbh(_mm512_maskz_loadu_ps(hi, row + 16), _mm512_maskz_loadu_ps(lo, row));
          _mm512_store_si512(reinterpret_cast<__m512i*>(&pairs[r][k / 2]), reinterpret_cast<const __m512i&>(v));
        }
      // The sums in locals: through the reference, GCC 12 stores them back at every pair.
      __m512 sum[Rows][P];
      for (int r = 0; r < Rows; ++r)
        for (int j = 0; j < P; ++j) sum[r][j] = acc[r][j];
      for (Index q = 0; q < np; ++q) {
        __m512bh b[P];
        for (int g = 0; g < Panels; ++g)
          for (int j = 0; j < Packets; ++j)
            b[g * Packets + j] = reinterpret_cast<__m512bh>(_mm512_loadu_si512(w[g] + 2 * j * S));
        for (int r = 0; r < Rows; ++r) {
          const __m512bh a = reinterpret_cast<__m512bh>(_mm512_set1_epi32(static_cast<int>(pairs[r][q])));
          for (int j = 0; j < P; ++j) sum[r][j] = _mm512_dpbf16_ps(sum[r][j], a, b[j]);
        }
        for (int g = 0; g < Panels; ++g) w[g] += 2 * width;
      }
      for (int r = 0; r < Rows; ++r)
        for (int j = 0; j < P; ++j) acc[r][j] = sum[r][j];
      continue;
    }
#endif
    for (int r = 0; r < Rows; ++r)
      for (Index q = 0; q < np; ++q) {
        const float* row = x + r * op.stride + k0 + 2 * q;
        const std::uint32_t even = bfloat16Bits(row[0]), odd = 2 * q + 1 < kb ? bfloat16Bits(row[1]) : 0u;
        pairs[r][q] = even | (odd << 16);
      }
    alignas(64) float sums[Rows][P * S];
    for (int r = 0; r < Rows; ++r)
      for (int j = 0; j < P; ++j) Eigen::internal::pstore(&sums[r][j * S], acc[r][j]);
    for (Index q = 0; q < np; ++q) {
      for (int r = 0; r < Rows; ++r) {
        const float xe = bfloat16Value(static_cast<std::uint16_t>(pairs[r][q]));
        const float xo = bfloat16Value(static_cast<std::uint16_t>(pairs[r][q] >> 16));
        for (int g = 0; g < Panels; ++g)
          for (int c = 0; c < width; ++c) {
            float& s = sums[r][g * width + c];
            s = addProductFlushed(s, xo, bfloat16Value(w[g][2 * c + 1]));
            s = addProductFlushed(s, xe, bfloat16Value(w[g][2 * c]));
          }
      }
      for (int g = 0; g < Panels; ++g) w[g] += 2 * width;
    }
    for (int r = 0; r < Rows; ++r)
      for (int j = 0; j < P; ++j) acc[r][j] = Eigen::internal::pload<Packet>(&sums[r][j * S]);
  }
}

}  // namespace dse::detail
