#pragma once
// Where the linear layers of a denoiser live in its one flat parameter vector (the optimiser's and
// the file's view of the model), the views of their weights and biases, and their initialisations.
//
// A layer y = W x + b of `in` inputs and `out` outputs stores W as out x in row-major (exactly
// PyTorch's nn.Linear.weight), then b: a PyTorch state_dict flattened in registration order is the
// vector. LinearLayout hands out these places in order; a convolution is the same with in = k cin.

#include <cmath>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/rng.hpp"

namespace dse {

// A linear layer's place in a parameter vector: W at `weight`, b at `bias`. bias < 0 for a layer
// without one; weight < 0 for an absent layer (e.g. an identity residual).
struct LinearLayer {
  Index in = 0, out = 0, weight = -1, bias = -1;

  [[nodiscard]] bool present() const { return weight >= 0; }
  // One past its last parameter.
  [[nodiscard]] Index end() const { return weight + out * in + (bias >= 0 ? out : 0); }
};

// Appends layers (and other parameter spans) to a parameter vector, in order.
class LinearLayout {
 public:
  LinearLayer linear(Index in, Index out, bool with_bias = true) {
    const LinearLayer layer{in, out, size_, with_bias ? size_ + out * in : -1};
    size_ = layer.end();
    return layer;
  }
  // `count` parameters that are not a linear layer's (e.g. GroupNorm's gamma, beta); their offset.
  Index span(Index count) {
    const Index begin = size_;
    size_ += count;
    return begin;
  }
  // Parameters laid out so far.
  [[nodiscard]] Index size() const { return size_; }

 private:
  Index size_ = 0;
};

template <class Scalar>
using WeightMap = Eigen::Map<const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>;
template <class Scalar>
using MutableWeightMap = Eigen::Map<Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>;
// Biases are row vectors: `y.rowwise() += bias` adds one to every row of a batch.
template <class Scalar>
using BiasMap = Eigen::Map<const Eigen::Matrix<Scalar, 1, Eigen::Dynamic>>;
template <class Scalar>
using MutableBiasMap = Eigen::Map<Eigen::Matrix<Scalar, 1, Eigen::Dynamic>>;

// The views of a layer in `params` (the parameters or a gradient of the same layout).
template <class Scalar>
WeightMap<Scalar> weightOf(const Scalar* params, const LinearLayer& l) {
  return WeightMap<Scalar>(params + l.weight, l.out, l.in);
}
template <class Scalar>
MutableWeightMap<Scalar> weightOf(Scalar* params, const LinearLayer& l) {
  return MutableWeightMap<Scalar>(params + l.weight, l.out, l.in);
}
template <class Scalar>
BiasMap<Scalar> biasOf(const Scalar* params, const LinearLayer& l) {
  return BiasMap<Scalar>(params + l.bias, l.out);
}
template <class Scalar>
MutableBiasMap<Scalar> biasOf(Scalar* params, const LinearLayer& l) {
  return MutableBiasMap<Scalar>(params + l.bias, l.out);
}

// Initialisations, each drawn through `rng` in parameter order so that a seed fixes the model.

// params[begin, end) uniform in [-bound, bound).
template <class Scalar>
void initUniform(Vector<Scalar>& params, Index begin, Index end, double bound, Rng& rng) {
  for (Index i = begin; i < end; ++i) params[i] = static_cast<Scalar>(rng.uniform(-bound, bound));
}

// PyTorch's default for nn.Linear and nn.Conv1d: weight and bias uniform in
// [-1/sqrt(fan_in), 1/sqrt(fan_in)).
template <class Scalar>
void initPyTorchDefault(Vector<Scalar>& params, Index begin, Index end, Index fan_in, Rng& rng) {
  initUniform(params, begin, end, 1.0 / std::sqrt(static_cast<double>(fan_in)), rng);
}

// Xavier-uniform weight (bound sqrt(6 / (in + out))); the bias is left as it is.
template <class Scalar>
void initXavierUniform(Vector<Scalar>& params, const LinearLayer& l, Rng& rng) {
  initUniform(params, l.weight, l.weight + l.out * l.in, std::sqrt(6.0 / static_cast<double>(l.in + l.out)), rng);
}

// Normal weight of standard deviation `stddev`; the bias is left as it is.
template <class Scalar>
void initNormal(Vector<Scalar>& params, const LinearLayer& l, double stddev, Rng& rng) {
  for (Index i = 0; i < l.out * l.in; ++i) params[l.weight + i] = static_cast<Scalar>(stddev * rng.normal());
}

}  // namespace dse
