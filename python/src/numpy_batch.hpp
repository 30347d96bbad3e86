#pragma once
// NumPy arrays <-> dse batches (one sample per row of a row-major matrix, dse/batch.hpp).
//
// In: a C-contiguous array of the right dtype is viewed in place (Eigen::Map, no copy); anything
// else (another dtype, a strided view) is converted once by pybind11's forcecast. Trajectory
// batches are (count, horizon, dof) arrays, viewed as count x (horizon * dof) rows, waypoint-major:
// exactly dse's layout, so the view is free.
// Out: a matrix is moved onto the heap and the array owns it through a capsule (no copy).
// Shape errors are dse::DimensionMismatch, so Python sees them as dse.DimensionMismatch.

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <string>
#include <utility>
#include <vector>

#include "dse/core.hpp"

namespace dse_python {

namespace py = pybind11;
using dse::Batch;
using dse::Index;

template <class Scalar>
using Array = py::array_t<Scalar, py::array::c_style | py::array::forcecast>;

template <class Scalar>
using ConstMap = Eigen::Map<const Batch<Scalar>>;

// A (rows, cols) view of a C-contiguous array with ndim in [min_ndim, max_ndim]: its last
// `trailing` axes are merged into the columns and the others into the rows.
template <class Scalar>
ConstMap<Scalar> viewRows(const Array<Scalar>& a, Index trailing, const char* what) {
  const auto ndim = static_cast<Index>(a.ndim());
  if (ndim < trailing)
    throw dse::DimensionMismatch(
        dse::formatMessage(what, ": expected an array of at least ", trailing, " dimensions, got ", ndim));
  Index rows = 1, cols = 1;
  for (Index i = 0; i < ndim; ++i) (i < ndim - trailing ? rows : cols) *= static_cast<Index>(a.shape(i));
  return ConstMap<Scalar>(a.data(), rows, cols);
}

// A (count, horizon, dof) array as count x (horizon * dof); `dof` > 0 is checked.
inline ConstMap<double> viewTrajectories(const Array<double>& a, const char* what, Index dof = 0) {
  if (a.ndim() != 3)
    throw dse::DimensionMismatch(
        dse::formatMessage(what, ": expected an array shaped (count, horizon, dof), got ", a.ndim(), " dimensions"));
  if (dof > 0 && a.shape(2) != dof)
    throw dse::DimensionMismatch(
        dse::formatMessage(what, ": ", a.shape(2), " joints per waypoint, the chain has ", dof));
  return ConstMap<double>(a.data(), a.shape(0), a.shape(1) * a.shape(2));
}

// A (n, dof) array or one (dof,) vector as an n x dof batch; `single` tells which it was.
inline ConstMap<double> viewConfigurations(const Array<double>& a, Index dof, const char* what, bool* single) {
  if (a.ndim() != 1 && a.ndim() != 2)
    throw dse::DimensionMismatch(
        dse::formatMessage(what, ": expected shape (dof,) or (count, dof), got ", a.ndim(), " dimensions"));
  *single = a.ndim() == 1;
  const Index cols = a.shape(a.ndim() - 1);
  if (cols != dof)
    throw dse::DimensionMismatch(dse::formatMessage(what, ": ", cols, " entries per configuration, expected ", dof));
  return ConstMap<double>(a.data(), *single ? 1 : a.shape(0), cols);
}

inline Eigen::VectorXd toVector(const Array<double>& a, const char* what) {
  if (a.ndim() != 1)
    throw dse::DimensionMismatch(dse::formatMessage(what, ": expected a vector, got ", a.ndim(), " dimensions"));
  return Eigen::Map<const Eigen::VectorXd>(a.data(), a.shape(0));
}

// An array of `shape` that owns `matrix` (moved, never copied); the sizes must agree.
template <class Derived>
py::array ownedArray(Derived&& matrix, std::vector<py::ssize_t> shape) {
  using Plain = std::remove_cvref_t<Derived>;
  using Scalar = typename Plain::Scalar;
  static_assert(Plain::IsRowMajor || Plain::ColsAtCompileTime == 1, "row-major or a vector");
  auto* owned = new Plain(std::forward<Derived>(matrix));
  py::capsule free(owned, [](void* p) { delete static_cast<Plain*>(p); });
  std::vector<py::ssize_t> strides(shape.size());
  py::ssize_t stride = sizeof(Scalar);
  for (std::size_t i = shape.size(); i-- > 0;) {
    strides[i] = stride;
    stride *= shape[i];
  }
  return py::array(py::dtype::of<Scalar>(), std::move(shape), std::move(strides), owned->data(), free);
}

inline py::array ownedVector(Eigen::VectorXd v) {
  const auto n = static_cast<py::ssize_t>(v.size());
  return ownedArray(std::move(v), {n});
}

// A read-only array viewing memory owned by `owner` (kept alive as the array's base).
template <class Scalar>
py::array readOnlyView(const Scalar* data, std::vector<py::ssize_t> shape, py::handle owner) {
  py::array out(py::dtype::of<Scalar>(), std::move(shape), {}, data, owner);
  py::detail::array_proxy(out.ptr())->flags &= ~py::detail::npy_api::NPY_ARRAY_WRITEABLE_;
  return out;
}

// A copy of a vector for Python (a small array: shifts, scales, limits, weights).
template <class Derived>
py::array copyVector(const Eigen::MatrixBase<Derived>& v) {
  Eigen::VectorXd copy = v.template cast<double>();
  return ownedVector(std::move(copy));
}

}  // namespace dse_python
