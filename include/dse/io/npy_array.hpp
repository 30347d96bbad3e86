#pragma once
// NpyArray: an n-dimensional array of float32, float64 or strings in C order, what a .npy file
// holds (dse/io/npy.hpp reads and writes it; dse/io/npz.hpp archives of them).

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>
#include <utility>
#include <variant>
#include <vector>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/error.hpp"

namespace dse {

enum class NpyDtype : int { kFloat32 = 0, kFloat64 = 1, kUnicode = 2 };

// The most dimensions an array may have (NumPy 2's limit; NumPy 1 allows 32).
inline constexpr std::size_t kNpyMaxRank = 64;

[[nodiscard]] inline const char* toString(NpyDtype dtype) {
  static constexpr const char* kNames[] = {"float32", "float64", "unicode"};
  return kNames[static_cast<int>(dtype)];
}

// An n-dimensional array in C order: element (i0, ..., ik) is values()[((i0 * d1 + i1) * d2 + ...)].
// Holds float32, float64 or strings (UTF-8 in memory, one per element).
class NpyArray {
 public:
  using Shape = std::vector<Index>;

  // An empty float64 array of shape (0,).
  NpyArray() : shape_{0}, values_(std::vector<double>{}) {}

  // Throws InvalidArgument for a negative dimension or more than kNpyMaxRank of them, and
  // DimensionMismatch unless the product of `shape` equals values.size() (the empty shape () is a
  // scalar: one value).
  NpyArray(Shape shape, std::vector<double> values) : shape_(std::move(shape)), values_(std::move(values)) { check(); }
  NpyArray(Shape shape, std::vector<float> values) : shape_(std::move(shape)), values_(std::move(values)) { check(); }
  // Strings must be valid UTF-8 without NUL characters (NumPy strips trailing NULs), else the
  // array cannot be written and serializeNpy throws InvalidArgument.
  NpyArray(Shape shape, std::vector<std::string> values) : shape_(std::move(shape)), values_(std::move(values)) {
    check();
  }

  // 0-d arrays, what np.save writes for a Python float or str.
  [[nodiscard]] static NpyArray scalar(double value) { return {Shape{}, std::vector<double>{value}}; }
  [[nodiscard]] static NpyArray string(std::string value) {
    return {Shape{}, std::vector<std::string>{std::move(value)}};
  }

  // The entries of `matrix` in row-major order, as float32 or float64 after its scalar type. The
  // shape defaults to (rows, cols); any other shape must have rows * cols elements
  // (DimensionMismatch), e.g. (count, horizon, dof) for a trajectory batch.
  template <class Derived>
  [[nodiscard]] static NpyArray fromMatrix(const Eigen::MatrixBase<Derived>& matrix, Shape shape = {}) {
    using Scalar = typename Derived::Scalar;
    static_assert(std::is_same_v<Scalar, float> || std::is_same_v<Scalar, double>,
                  "NpyArray::fromMatrix: the scalar type must be float or double");
    if (shape.empty()) shape = {matrix.rows(), matrix.cols()};
    std::vector<Scalar> values(static_cast<std::size_t>(matrix.size()));
    for (Index r = 0, i = 0; r < matrix.rows(); ++r)
      for (Index c = 0; c < matrix.cols(); ++c) values[static_cast<std::size_t>(i++)] = matrix(r, c);
    return {std::move(shape), std::move(values)};
  }

  [[nodiscard]] const Shape& shape() const { return shape_; }
  [[nodiscard]] Index rank() const { return static_cast<Index>(shape_.size()); }
  [[nodiscard]] Index size() const {
    return std::visit([](const auto& v) { return static_cast<Index>(v.size()); }, values_);
  }
  [[nodiscard]] NpyDtype dtype() const { return static_cast<NpyDtype>(values_.index()); }

  // The values as stored; T must match dtype() (float, double or std::string), else InvalidArgument.
  template <class T>
  [[nodiscard]] const std::vector<T>& values() const {
    if (const auto* v = std::get_if<std::vector<T>>(&values_)) return *v;
    throw InvalidArgument(
        formatMessage("NpyArray::values: the array holds ", toString(dtype()), ", not the requested type"));
  }

  // The numbers as a row-major matrix: shape[0] rows and the product of the other dimensions as
  // columns ((n,) gives n x 1, () gives 1 x 1). float32 widens to double exactly; double narrows to
  // float by rounding to nearest. A string array throws InvalidArgument.
  template <class Scalar>
  [[nodiscard]] Batch<Scalar> toBatch() const {
    const Index rows = rank() == 0 ? 1 : shape_[0];
    Index cols = 1;
    for (std::size_t d = 1; d < shape_.size(); ++d)
      if (__builtin_mul_overflow(cols, shape_[d], &cols))
        throw InvalidArgument(formatMessage("NpyArray::toBatch: shape ", shapeString(), " overflows"));
    Batch<Scalar> out(rows, cols);
    const auto copy = [&](const auto& v) {
      for (Index i = 0; i < out.size(); ++i) out.data()[i] = static_cast<Scalar>(v[static_cast<std::size_t>(i)]);
    };
    if (dtype() == NpyDtype::kFloat64)
      copy(values<double>());
    else if (dtype() == NpyDtype::kFloat32)
      copy(values<float>());
    else
      throw InvalidArgument("NpyArray::toBatch: the array holds strings, not numbers");
    return out;
  }

  // NumPy's spelling of the shape: "()", "(3,)", "(2, 3)".
  [[nodiscard]] std::string shapeString() const { return shapeString(shape_); }
  [[nodiscard]] static std::string shapeString(const Shape& shape) {
    std::string out = "(";
    for (std::size_t i = 0; i < shape.size(); ++i) out += (i ? ", " : "") + std::to_string(shape[i]);
    return out + (shape.size() == 1 ? ",)" : ")");
  }

 private:
  void check() const {
    if (shape_.size() > kNpyMaxRank)
      throw InvalidArgument(formatMessage("NpyArray: ", shape_.size(), " dimensions, at most ", kNpyMaxRank));
    Index product = 1;
    for (const Index d : shape_) {
      if (d < 0) throw InvalidArgument(formatMessage("NpyArray: shape ", shapeString(), " has a negative dimension"));
      // Saturates instead of overflowing: any product above size() is a mismatch anyway.
      product = (d != 0 && product > size() / d) ? size() + 1 : product * d;
    }
    if (product != size())
      throw DimensionMismatch(
          formatMessage("NpyArray: shape ", shapeString(), " needs ", product, " values, got ", size()));
  }

  Shape shape_;
  std::variant<std::vector<float>, std::vector<double>, std::vector<std::string>> values_;
};

}  // namespace dse
