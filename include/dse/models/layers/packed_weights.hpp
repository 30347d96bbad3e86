#pragma once
// PackedWeights: a weight matrix laid out once for the batch product Y = sum_s X_s M_s^T + b that a
// model makes many times with the same weights (every step of a sampling run, every row chunk of a
// training step), and that product, packedProduct.
//
// Eigen's general product packs both operands again on every call, which at the denoisers' shapes
// (a chunk of <= 32 rows, K <= 300, N <= 256) costs a large share of a composed sampling run
// (docs/design.md, "Packed weights"). Here M (N outputs x K inputs) is packed
// once, in panels of kPanelPackets SIMD packets of outputs: panel p holds, for k = 0 .. K-1, the
// entries M(p P + j, k), j < P, contiguously (P = kPanelPackets * packet size; zero past N; the
// last panel has only the packets it needs). The product keeps a block of up to kMaxRows rows x one
// panel of accumulators in registers, broadcasts X's entries straight from the caller's row-major
// batch (X is never copied) and streams the panel, which stays in L1 for the next row blocks.
//
// Rounding: every output is the sum over the segments s in order and k in order, one fused
// multiply-add per term where the CPU has them, then plus the bias. A row's result depends on that
// row alone: not on the number of rows, their split into blocks or the thread that computes them.
//
// Storage: the entries are kept as Scalar, or for float as IEEE half (Stored = Eigen::half), which
// halves the bytes a product streams; they are widened to float as they are loaded (F16C's
// vcvtph2ps on AVX2 and AVX-512) and every sum is still taken in float. A batch-1 call is bound by
// those bytes (docs/performance.md). pack() rounds to the nearest half; callers check the range.
//
// bfloat16 products (Stored = Eigen::bfloat16, for float): the entries and X's entries are both
// rounded to bfloat16 and multiplied in pairs of consecutive k, summed in float (AVX512_BF16's
// vdpbf16ps, dse/models/layers/bfloat16_pairs.hpp, which gives the rounding rule). Panel p then
// holds, for each pair q, the entries M(p P + j, 2q) and M(p P + j, 2q + 1) side by side (zero past
// K). Only the forward product (X row-major) is provided.
//
// Eigen::internal's packet functions (pset1, pload, pmadd, ...) are the same ones Eigen's own
// kernels are written with; they select SSE, AVX, AVX-512, NEON or plain scalars at compile time.

#include <algorithm>
#include <array>
#include <span>
#include <type_traits>

#include <Eigen/Core>

#include "dse/assert.hpp"
#include "dse/batch.hpp"
#include "dse/models/layers/bfloat16_pairs.hpp"

namespace dse {

template <class Scalar, class Stored = Scalar>
class PackedWeights {
  static_assert(std::is_same_v<Stored, Scalar> ||
                    (std::is_same_v<Scalar, float> &&
                     (std::is_same_v<Stored, Eigen::half> || std::is_same_v<Stored, Eigen::bfloat16>)),
                "PackedWeights stores Scalar, or float as Eigen::half or Eigen::bfloat16");

 public:
  // Entries in pairs of consecutive k (bfloat16 products), K padded to even.
  static constexpr bool kPairs = std::is_same_v<Stored, Eigen::bfloat16>;
  using Packet = typename Eigen::internal::packet_traits<Scalar>::type;
  static constexpr int kPacketSize = Eigen::internal::unpacket_traits<Packet>::size;
  // The tile of accumulators as large as the vector registers allow: with 32 (AVX-512), 8 rows x
  // 3 packets (24 accumulators + 3 weights + 1 broadcast); with 16 (AVX2, SSE), 6 rows x 2 packets
  // (12 + 2 + 1; faster than 4 rows x 3 on AVX2, docs/design.md, "Packed weights").
  static constexpr int kPanelPackets = EIGEN_ARCH_DEFAULT_NUMBER_OF_REGISTERS >= 32 ? 3 : 2;
  static constexpr int kPanel = kPanelPackets * kPacketSize;
  static constexpr int kMaxRows = EIGEN_ARCH_DEFAULT_NUMBER_OF_REGISTERS >= 32 ? 8 : 6;
  // Panels a single row's tile covers: 9 (AVX-512) or 8 (AVX2) independent sums, enough to keep
  // both multiply-add pipes busy through their latency; one panel gave 3 or 2, and a batch-1 call
  // on AVX2 ran at the latency's rate, not memory's.
  static constexpr int kOneRowPanels = EIGEN_ARCH_DEFAULT_NUMBER_OF_REGISTERS >= 32 ? 3 : 4;

  PackedWeights() = default;
  // Packs m (N x K): the product then computes X m^T.
  template <class Derived>
  explicit PackedWeights(const Eigen::MatrixBase<Derived>& m) {
    pack(m);
  }

  // Re-packs from m (N x K). The storage only grows, so one object can pack matrices of several
  // shapes in turn without allocating again.
  template <class Derived>
  void pack(const Eigen::MatrixBase<Derived>& m) {
    outputs_ = m.rows();
    depth_ = m.cols();
    // No inputs (an empty observation or embedding block) or no outputs: nothing to store, and the
    // product adds no term. Storage of no entries has no address, so no panel view is formed.
    if (depth_ == 0 || outputs_ == 0) return;
    const Index panels = numPanels();
    if (data_.size() < panels * storedDepth() * kPanel) data_.resize(panels * storedDepth() * kPanel);
    if constexpr (kPairs) {
      packPairs(m);
      return;
    }
    using PanelMap = Eigen::Map<Eigen::Matrix<Stored, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>;
    for (Index p = 0; p < panels; ++p) {
      const Index j0 = p * kPanel, width = panelPackets(p) * kPacketSize, valid = std::min(width, outputs_ - j0);
      // Panel p is m's rows j0 .. j0 + width transposed (depth x width, row-major).
      PanelMap panel(data_.data() + p * depth_ * kPanel, depth_, width);
      if constexpr (kRowMajorInMemory<Derived> && std::is_same_v<Stored, Scalar>) {
        if (m.derived().innerStride() == 1) {
          transposeRows(m.derived().data() + j0 * m.derived().outerStride(), m.derived().outerStride(), valid, panel);
          continue;
        }
      }
      // A transpose in memory (the reverse passes' W^T, the trainer's activations): contiguous
      // copies, which Eigen vectorises.
      panel.leftCols(valid) = m.middleRows(j0, valid).transpose().template cast<Scalar>().template cast<Stored>();
      panel.rightCols(width - valid).setZero();
    }
  }

  // N and K of the packed matrix.
  [[nodiscard]] Index outputs() const { return outputs_; }
  [[nodiscard]] Index depth() const { return depth_; }

  [[nodiscard]] Index numPanels() const { return (outputs_ + kPanel - 1) / kPanel; }
  // Packets in panel p: kPanelPackets except possibly in the last one.
  [[nodiscard]] int panelPackets(Index p) const {
    const Index rest = outputs_ - p * kPanel;
    return rest >= kPanel ? kPanelPackets : static_cast<int>((rest + kPacketSize - 1) / kPacketSize);
  }
  // Panel p, aligned to the packet: depth() rows of panelPackets(p) packets (null when depth() is 0).
  [[nodiscard]] const Stored* panel(Index p) const {
    return depth_ == 0 ? nullptr : data_.data() + p * storedDepth() * kPanel;
  }
  // Bytes of the packed entries, the zero padding included: what one pass of a product reads.
  [[nodiscard]] Index bytes() const {
    const Index packets = (outputs_ + kPacketSize - 1) / kPacketSize;
    return packets * kPacketSize * storedDepth() * Index{sizeof(Stored)};
  }
  // Rows of k a panel stores: depth(), or with pairs depth() rounded up to even.
  [[nodiscard]] Index storedDepth() const { return kPairs ? (depth_ + 1) / 2 * 2 : depth_; }

 private:
  template <class Derived>
  static constexpr bool kRowMajorInMemory =
      (Derived::Flags & Eigen::DirectAccessBit) != 0 &&
      bool(Derived::IsRowMajor) && std::is_same_v<typename Derived::Scalar, Scalar>;

  // panel (depth x width) = the `rows` rows of src (row stride ld, depth entries each) transposed,
  // zero past them. A panel of a row-major matrix gathers a column per row of the panel: in square
  // blocks transposed in registers (Eigen's ptranspose), that is a load and a store per packet
  // instead of per entry (the forward weights are packed at every training step). The blocks are
  // 256-bit also on AVX-512, where GCC 12 warns inside Eigen's 512-bit transposes. (A packet type's
  // alignment attribute does not survive as a template argument; Eigen silences the same warning.)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wignored-attributes"
  template <class Panel>
  void transposeRows(const Scalar* src, Index ld, Index rows, Panel& panel) const {
    using namespace Eigen::internal;
    using Block =
        std::conditional_t<kPacketSize * sizeof(Scalar) == 64, typename unpacket_traits<Packet>::half, Packet>;
    constexpr int S = unpacket_traits<Block>::size;
    const Index width = panel.cols();
    Scalar* out = panel.data();
    Index j = 0;
    if constexpr (S > 1) {
      for (; j + S <= rows; j += S) {
        Index k = 0;
        for (; k + S <= depth_; k += S) {
          PacketBlock<Block, S> block;
          for (int i = 0; i < S; ++i) block.packet[i] = ploadu<Block>(src + (j + i) * ld + k);
          ptranspose(block);
          for (int i = 0; i < S; ++i) pstoreu(out + (k + i) * width + j, block.packet[i]);
        }
        for (; k < depth_; ++k)
          for (Index i = 0; i < S; ++i) out[k * width + j + i] = src[(j + i) * ld + k];
      }
    }
    for (; j < rows; ++j)
      for (Index k = 0; k < depth_; ++k) out[k * width + j] = src[j * ld + k];
    panel.rightCols(width - rows).setZero();
  }
#pragma GCC diagnostic pop

  template <class Derived>
  void packPairs(const Eigen::MatrixBase<Derived>& m) {
    for (Index p = 0; p < numPanels(); ++p) {
      const Index j0 = p * kPanel, width = panelPackets(p) * kPacketSize;
      detail::packPairPanel(m, j0, std::min(width, outputs_ - j0), width,
                            reinterpret_cast<std::uint16_t*>(data_.data() + p * storedDepth() * kPanel));
    }
  }

  Index outputs_ = 0, depth_ = 0;
  Vector<Stored> data_;  // aligned by Eigen to its widest packet
};

// One term X M^T of a packed product: X is rows x weights->depth(), row-major with row stride
// `stride`, starting at `x`.
template <class Scalar, class Stored = Scalar>
struct PackedOperand {
  const Scalar* x;
  Index stride;
  const PackedWeights<Scalar, Stored>* weights;
};

// The operand for rows [r0, r0 + n) of a row-major Eigen block or Ref and packed weights.
template <class Rows, class Scalar = typename Rows::Scalar, class Stored>
PackedOperand<Scalar, Stored> packedOperand(const Rows& x, const PackedWeights<Scalar, Stored>& weights) {
  static_assert(bool(Rows::IsRowMajor), "packedOperand needs row-major rows");
  DSE_ASSERT(x.cols() == weights.depth() && x.innerStride() == 1);
  return {x.data(), x.outerStride(), &weights};
}

namespace detail {

// Where a packed product writes: y (row stride y_stride) = init + sum_s X_s M_s^T + bias, with
// the sum accumulated onto init (row stride init_stride; null: from zero) and bias a row of N (or
// null); with Accumulate, y += that instead.
template <class Scalar>
struct PackedOutput {
  Scalar* y;
  Index y_stride;
  const Scalar* bias = nullptr;
  const Scalar* init = nullptr;
  Index init_stride = 0;
};

// A packet of weights widened to Scalar: as it is, or from half precision.
template <class Packet, class Stored>
EIGEN_ALWAYS_INLINE Packet loadWeights(const Stored* w) {
  using namespace Eigen::internal;
  using Scalar = typename unpacket_traits<Packet>::type;
  if constexpr (std::is_same_v<Stored, Scalar>) {
    return pload<Packet>(w);
  } else {
    constexpr int S = unpacket_traits<Packet>::size;
    // F16C's conversion directly: Eigen 3.4.0's half2float falls back to scalars under GCC (its
    // EIGEN_HAS_FP16_C test requires clang).
#if defined(EIGEN_VECTORIZE_AVX512) && defined(__F16C__)
    if constexpr (S == 16) return _mm512_cvtph_ps(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(w)));
#endif
#if defined(EIGEN_VECTORIZE_AVX) && defined(__F16C__)
    if constexpr (S == 8) return _mm256_cvtph_ps(_mm_loadu_si128(reinterpret_cast<const __m128i*>(w)));
#endif
    alignas(64) Scalar wide[S];
    for (int i = 0; i < S; ++i) wide[i] = static_cast<Scalar>(w[i]);
    return pload<Packet>(wide);
  }
}

// One block of Rows rows by Panels consecutive panels of Packets packets each (see PackedOutput):
// `valid` outputs from the first panel's first are stored (the rest is zero padding). Several
// panels are for a single row, whose one panel would give too few independent sums to hide the
// multiply-add's latency; each output's sum is the same either way. With KMajor an operand's
// row r, entry k is x[k * stride + r] instead of x[r * stride + k].
template <class Scalar, class Stored, bool Accumulate, bool KMajor, int Rows, int Packets, int Panels = 1>
void packedTile(std::span<const PackedOperand<Scalar, Stored>> operands, Index panel, Index r0, Index valid,
                const PackedOutput<Scalar>& to) {
  using Weights = PackedWeights<Scalar, Stored>;
  using Packet = typename Weights::Packet;
  using namespace Eigen::internal;
  static_assert(Panels == 1 || Packets == Weights::kPanelPackets, "several panels are whole panels");
  constexpr int S = Weights::kPacketSize, width = Packets * S, P = Panels * Packets;
  const Index c0 = panel * Weights::kPanel;
  Packet acc[Rows][P];
  for (int r = 0; r < Rows; ++r)
    for (int j = 0; j < P; ++j) {
      const Index col = j * S;
      if (!to.init) {
        acc[r][j] = pset1<Packet>(Scalar(0));
      } else if (valid - col >= S) {
        acc[r][j] = ploadu<Packet>(to.init + (r0 + r) * to.init_stride + c0 + col);
      } else {
        alignas(64) Scalar head[S] = {};
        for (Index i = 0; i < valid - col; ++i) head[i] = to.init[(r0 + r) * to.init_stride + c0 + col + i];
        acc[r][j] = pload<Packet>(head);
      }
    }
  for (const PackedOperand<Scalar, Stored>& op : operands) {
    if (op.weights->depth() == 0) continue;  // no term; its x and panels may have no address
    if constexpr (Weights::kPairs) {
      static_assert(!KMajor, "bfloat16 products take X row-major");
      addPairProducts<Rows, Packets, Panels>(op, panel, r0, acc);
    } else {
      const Stored* w[Panels];
      for (int q = 0; q < Panels; ++q) w[q] = op.weights->panel(panel + q);
      const Scalar* x = KMajor ? op.x + r0 : op.x + r0 * op.stride;
      const Index depth = op.weights->depth(), stride = op.stride;
      for (Index k = 0; k < depth; ++k) {
        Packet b[P];
        for (int q = 0; q < Panels; ++q)
          for (int j = 0; j < Packets; ++j) b[q * Packets + j] = loadWeights<Packet>(w[q] + j * S);
        for (int r = 0; r < Rows; ++r) {
          const Packet a = pset1<Packet>(KMajor ? x[k * stride + r] : x[r * stride + k]);
          for (int j = 0; j < P; ++j) acc[r][j] = pmadd(a, b[j], acc[r][j]);
        }
        for (int q = 0; q < Panels; ++q) w[q] += width;
      }
    }
  }
  const Scalar* bias = to.bias;
  for (int r = 0; r < Rows; ++r) {
    Scalar* out = to.y + (r0 + r) * to.y_stride + c0;
    for (int j = 0; j < P; ++j) {
      const Index col = j * S;
      if (valid - col >= S) {
        Packet v = bias ? padd(acc[r][j], ploadu<Packet>(bias + c0 + col)) : acc[r][j];
        if constexpr (Accumulate) v = padd(ploadu<Packet>(out + col), v);
        pstoreu(out + col, v);
      } else if (valid > col) {
        alignas(64) Scalar tail[S];
        pstore(tail, acc[r][j]);
        for (Index i = 0; i < valid - col; ++i) {
          const Scalar v = bias ? tail[i] + bias[c0 + col + i] : tail[i];
          if constexpr (Accumulate)
            out[col + i] += v;
          else
            out[col + i] = v;
        }
      }
    }
  }
}

template <class Scalar, class Stored, bool Accumulate, bool KMajor, int Packets,
          int Rows = PackedWeights<Scalar, Stored>::kMaxRows>
void packedTileOfRows(int rows, std::span<const PackedOperand<Scalar, Stored>> operands, Index panel, Index r0,
                      Index valid, const PackedOutput<Scalar>& to) {
  if constexpr (Rows >= 1) {
    if (rows == Rows)
      return packedTile<Scalar, Stored, Accumulate, KMajor, Rows, Packets>(operands, panel, r0, valid, to);
    packedTileOfRows<Scalar, Stored, Accumulate, KMajor, Packets, Rows - 1>(rows, operands, panel, r0, valid, to);
  }
}

template <class Scalar, class Stored, bool Accumulate, bool KMajor,
          int Packets = PackedWeights<Scalar, Stored>::kPanelPackets>
void packedTileOf(int packets, int rows, std::span<const PackedOperand<Scalar, Stored>> operands, Index panel, Index r0,
                  Index valid, const PackedOutput<Scalar>& to) {
  if constexpr (Packets >= 1) {
    if (packets == Packets)
      return packedTileOfRows<Scalar, Stored, Accumulate, KMajor, Packets>(rows, operands, panel, r0, valid, to);
    packedTileOf<Scalar, Stored, Accumulate, KMajor, Packets - 1>(packets, rows, operands, panel, r0, valid, to);
  }
}

template <bool Accumulate, bool KMajor = false, class Scalar, class Stored>
void packedProductInto(std::span<const PackedOperand<Scalar, Stored>> operands, Index rows,
                       const PackedOutput<Scalar>& to) {
  using Weights = PackedWeights<Scalar, Stored>;
  if (rows == 0 || operands.empty()) return;
  const Weights& first = *operands.front().weights;
  for ([[maybe_unused]] const PackedOperand<Scalar, Stored>& op : operands)
    DSE_ASSERT(op.weights->outputs() == first.outputs());
  // Near-equal row blocks of at most kMaxRows: 25 rows are 7 + 6 + 6 + 6, not 8 + 8 + 8 + 1.
  // Panels outside, row blocks inside: each panel comes from memory once and is then reused from
  // L1 by every row block, whereas rows outside streamed the whole matrix once per block (with ten
  // composed members the weights do not stay in L2).
  const Index blocks = (rows + Weights::kMaxRows - 1) / Weights::kMaxRows;
  const Index base = rows / blocks, taller = rows % blocks;
  Index p = 0;
  if (rows == 1) {
    // A single row (batch-1 replanning) takes kOneRowPanels whole panels at a time.
    constexpr int G = Weights::kOneRowPanels;
    for (; (p + G) * Weights::kPanel <= first.outputs(); p += G)
      packedTile<Scalar, Stored, Accumulate, KMajor, 1, Weights::kPanelPackets, G>(operands, p, 0, G * Weights::kPanel,
                                                                                   to);
  }
  for (; p < first.numPanels(); ++p) {
    const Index valid = std::min<Index>(Weights::kPanel, first.outputs() - p * Weights::kPanel);
    for (Index b = 0, r0 = 0; b < blocks; ++b) {
      const int block_rows = static_cast<int>(base + (b < taller ? 1 : 0));
      packedTileOf<Scalar, Stored, Accumulate, KMajor>(first.panelPackets(p), block_rows, operands, p, r0, valid, to);
      r0 += block_rows;
    }
  }
}

}  // namespace detail

// y (rows x N, row-major, row stride y_stride) = sum_s X_s M_s^T + bias, with bias a row of N (or
// null for none). Every operand's weights have the same N; y must not alias an X. Runs on the
// calling thread and allocates nothing.
template <class Scalar, class Stored>
void packedProduct(std::span<const PackedOperand<Scalar, Stored>> operands, Index rows,
                   std::type_identity_t<const Scalar*> bias, Scalar* y, Index y_stride) {
  detail::packedProductInto<false>(operands, rows, detail::PackedOutput<Scalar>{y, y_stride, bias});
}
template <class Scalar, class Stored, std::size_t N>
void packedProduct(const std::array<PackedOperand<Scalar, Stored>, N>& operands, Index rows,
                   std::type_identity_t<const Scalar*> bias, Scalar* y, Index y_stride) {
  packedProduct(std::span<const PackedOperand<Scalar, Stored>>(operands), rows, bias, y, y_stride);
}

// y = x M^T + bias for one operand: x and y row-major Eigen blocks whose rows are samples (y's
// rows x N), bias a row of N or null. The layers' product, as packedProduct.
template <class X, class Scalar, class Stored, class Y>
void packedMultiply(const X& x, const PackedWeights<Scalar, Stored>& weights, std::type_identity_t<const Scalar*> bias,
                    Y& y) {
  packedProduct(std::array{packedOperand(x, weights)}, x.rows(), bias, y.data(), y.outerStride());
}

// y = (init + sum_s X_s M_s^T) + bias, the sum accumulated onto init (rows x N, row stride
// init_stride; it may be y itself): a term computed once, such as a constant input's, continues
// the sum as its own operand there would, bit for bit. Otherwise as packedProduct.
template <class Scalar, class Stored, std::size_t N>
void packedProductOnto(const Scalar* init, Index init_stride,
                       const std::array<PackedOperand<Scalar, Stored>, N>& operands, Index rows,
                       std::type_identity_t<const Scalar*> bias, Scalar* y, Index y_stride) {
  detail::packedProductInto<false>(std::span<const PackedOperand<Scalar, Stored>>(operands), rows,
                                   detail::PackedOutput<Scalar>{y, y_stride, bias, init, init_stride});
}

// y += sum_s X_s M_s^T, otherwise as packedProduct (a gradient accumulated over row chunks).
template <class Scalar, class Stored>
void packedProductAdd(std::span<const PackedOperand<Scalar, Stored>> operands, Index rows, Scalar* y, Index y_stride) {
  detail::packedProductInto<true>(operands, rows, detail::PackedOutput<Scalar>{y, y_stride});
}

// y (rows x N) += A M^T for A given by its transpose a (K x rows, row-major with row stride
// a_stride): a layer's weight gradient dz^T X reads dz (rows of samples) as it is, with X^T packed.
// Rounds as packedProductAdd on the transposed A, to the bit.
template <class Scalar>
void packedProductAddTransposed(const Scalar* a, Index a_stride, const PackedWeights<Scalar>& weights, Index rows,
                                Scalar* y, Index y_stride) {
  const std::array operand{PackedOperand<Scalar>{a, a_stride, &weights}};
  detail::packedProductInto<true, true>(std::span<const PackedOperand<Scalar>>(operand), rows,
                                        detail::PackedOutput<Scalar>{y, y_stride});
}

// y = A M^T, otherwise as packedProductAddTransposed: the bits of adding onto zeros, without
// zeroing y or reading it (a weight gradient written, not accumulated).
template <class Scalar>
void packedProductTransposed(const Scalar* a, Index a_stride, const PackedWeights<Scalar>& weights, Index rows,
                             Scalar* y, Index y_stride) {
  const std::array operand{PackedOperand<Scalar>{a, a_stride, &weights}};
  detail::packedProductInto<false, true>(std::span<const PackedOperand<Scalar>>(operand), rows,
                                         detail::PackedOutput<Scalar>{y, y_stride});
}

}  // namespace dse
