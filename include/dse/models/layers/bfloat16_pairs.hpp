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
#include <type_traits>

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

// x rounded to the nearest bfloat16, ties to even, as Eigen::bfloat16(x) (a NaN to the quiet
// NaN of its sign), in integer steps without a branch that GCC vectorises.
inline std::uint16_t roundedBfloat16Bits(float x) {
  const auto u = Eigen::numext::bit_cast<std::uint32_t>(x);
  const std::uint32_t rounded = (u + 0x7fffu + ((u >> 16) & 1u)) >> 16;
  const std::uint32_t nan = ((u >> 16) & 0x8000u) | 0x7fc0u;
  return static_cast<std::uint16_t>((u & 0x7fffffffu) > 0x7f800000u ? nan : rounded);
}

// Entries k and k + 1 of a row (k + 1 < depth) as one pair: k in the low half.
inline std::uint32_t pairWord(const float* row, Index k) {
  return roundedBfloat16Bits(row[k]) | static_cast<std::uint32_t>(roundedBfloat16Bits(row[k + 1])) << 16;
}

// One panel of PackedWeights<float, Eigen::bfloat16>: (m(j0 + j, 2q), m(j0 + j, 2q + 1)) at
// out[2 (q width + j)], j < valid, as bfloat16 bits; zero past m's rows and columns. A training
// step repacks its weights every step, so a direct-access m is read in its storage order: a
// row-major one (the forward weights) a row at a time into pairs, which blocks of 8 x 8 register
// transposes (Eigen's ptranspose; moves only, so the bits stay) place a panel row apart; a
// column-major one (the reverse passes' W^T) two columns at a time, interleaved.
// (GCC 12 warns that Packet8f's alignment attribute is dropped as a template argument, as in
// packed_weights.hpp's transposes.)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wignored-attributes"
template <class Derived>
void packPairPanel(const Eigen::MatrixBase<Derived>& m, Index j0, Index valid, Index width, std::uint16_t* out) {
  using namespace Eigen::internal;
  const Index depth = m.cols(), pairs = (depth + 1) / 2, even = depth / 2;
  const auto set = [&](Index q, Index j, std::uint32_t word) {
    out[2 * (q * width + j)] = static_cast<std::uint16_t>(word);
    out[2 * (q * width + j) + 1] = static_cast<std::uint16_t>(word >> 16);
  };
  for (Index q = 0; q < pairs; ++q)
    for (Index j = valid; j < width; ++j) set(q, j, 0);
  if constexpr ((Derived::Flags & Eigen::DirectAccessBit) != 0 && std::is_same_v<typename Derived::Scalar, float>) {
    const Derived& d = m.derived();
    if (d.innerStride() == 1) {
      const float* data = d.data();
      const Index ld = d.outerStride();
      if constexpr (bool(Derived::IsRowMajor)) {
        Index j = 0;
#if defined(EIGEN_VECTORIZE_AVX)
        constexpr int S = 8;
        constexpr Index QB = 128;
        alignas(32) float words[S][QB];  // the pairs' bits, as floats for the transposes
        for (; j + S <= valid; j += S)
          for (Index q0 = 0; q0 < pairs; q0 += QB) {
            const Index qb = std::min(QB, pairs - q0);
            for (int i = 0; i < S; ++i) {
              const float* row = data + (j0 + j + i) * ld;
              for (Index q = q0; q < std::min(q0 + qb, even); ++q)
                words[i][q - q0] = Eigen::numext::bit_cast<float>(pairWord(row, 2 * q));
              if (q0 + qb > even)  // odd depth: the last pair's high half is zero
                words[i][even - q0] =
                    Eigen::numext::bit_cast<float>(static_cast<std::uint32_t>(roundedBfloat16Bits(row[depth - 1])));
            }
            float* panel = reinterpret_cast<float*>(out);
            Index q = 0;
            for (; q + S <= qb; q += S) {
              PacketBlock<Packet8f, S> block;
              for (int i = 0; i < S; ++i) block.packet[i] = ploadu<Packet8f>(&words[i][q]);
              ptranspose(block);
              for (int i = 0; i < S; ++i) pstoreu(panel + (q0 + q + i) * width + j, block.packet[i]);
            }
            for (; q < qb; ++q)
              for (int i = 0; i < S; ++i) set(q0 + q, j + i, Eigen::numext::bit_cast<std::uint32_t>(words[i][q]));
          }
#endif
        for (; j < valid; ++j) {
          const float* row = data + (j0 + j) * ld;
          for (Index q = 0; q < even; ++q) set(q, j, pairWord(row, 2 * q));
          if (depth % 2 != 0) set(even, j, roundedBfloat16Bits(row[depth - 1]));
        }
      } else {
        for (Index q = 0; q < pairs; ++q) {
          const float* low = data + 2 * q * ld + j0;
          std::uint16_t* o = out + 2 * q * width;
          if (2 * q + 1 < depth) {
            const float* high = low + ld;
            for (Index j = 0; j < valid; ++j) {
              o[2 * j] = roundedBfloat16Bits(low[j]);
              o[2 * j + 1] = roundedBfloat16Bits(high[j]);
            }
          } else {
            for (Index j = 0; j < valid; ++j) {
              o[2 * j] = roundedBfloat16Bits(low[j]);
              o[2 * j + 1] = 0;
            }
          }
        }
      }
      return;
    }
  }
  for (Index j = 0; j < valid; ++j) {
    for (Index k = 0; k < depth; ++k)
      out[2 * ((k / 2) * width + j) + (k & 1)] = roundedBfloat16Bits(static_cast<float>(m(j0 + j, k)));
    if (depth % 2 != 0) out[2 * (even * width + j) + 1] = 0;
  }
}
#pragma GCC diagnostic pop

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
