#pragma once
// The batch layout every dse algorithm shares.
//
// A batch is a row-major matrix with one sample per row. A trajectory of `horizon` waypoints of a
// `dof`-joint robot is one row of horizon * dof entries, waypoint-major: entry (k * dof + j) is joint
// j at waypoint k. This is exactly NumPy's C order for an array shaped (count, horizon, dof), so a
// batch and a .npy file share one memory layout: reading or writing one is a single contiguous
// copy, with no reordering.

#include <algorithm>
#include <cstddef>

#include <Eigen/Core>

namespace dse {

using Index = Eigen::Index;
inline constexpr int Dynamic = Eigen::Dynamic;

// Workspaces that hold fixed-size Eigen matrices are aligned to this (the widest packet, AVX-512).
// Eigen picks its vectorised code path by the run-time alignment of such members; were a workspace
// only 16- or 32-byte aligned, its layout mod 64 would depend on the thread's stack or heap arena,
// and one computation would round differently on different threads (measured on the DLS IK).
inline constexpr std::size_t kWorkspaceAlignment = 64;

template <class Scalar>
using Batch = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

template <class Scalar>
using BatchRef = Eigen::Ref<Batch<Scalar>>;

template <class Scalar>
using ConstBatchRef = Eigen::Ref<const Batch<Scalar>>;

template <class Scalar>
using Vector = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;

// A workspace buffer grown to at least `rows` rows of `cols` columns, never shrunk in rows: it
// serves the largest batch seen and is reused afterwards without allocating.
template <class Scalar>
void growBatch(Batch<Scalar>& m, Index rows, Index cols) {
  if (m.rows() < rows || m.cols() != cols) m.resize(std::max(rows, m.rows()), cols);
}

// A workspace vector grown to at least `size` entries, never shrunk.
template <class Scalar>
void growVector(Vector<Scalar>& v, Index size) {
  if (v.size() < size) v.resize(size);
}

}  // namespace dse
