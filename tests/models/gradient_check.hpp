#pragma once
// The gradient checks the denoiser tests share (MLP and DiT alike): seeded random inputs, a
// training loss whose derivative in eps is known, and central differences of the noise VJP and of
// the parameter gradient, all at float64. Works for any dse::TrainableModel whose Workspace serves
// predictNoise, trainingForward and trainingBackward.

#include <cstdint>
#include <vector>

#include "dse/batch.hpp"
#include "dse/rng.hpp"
#include "random_batch.hpp"

namespace dse::test {

inline double maxAbs(const auto& m) { return m.cwiseAbs().maxCoeff(); }

// L(theta) = sum_ij C_ij eps_ij + 0.5 sum_ij eps_ij^2 over a minibatch with a step per row, so
// d L / d eps = C + eps (written to d_eps when given).
template <class Model>
double trainingLoss(const Model& m, const Batch<double>& a, const std::vector<int>& t, const Batch<double>& o,
                    const Batch<double>& c, Batch<double>* d_eps = nullptr) {
  typename Model::Workspace ws;
  Batch<double> eps(a.rows(), a.cols());
  m.trainingForward(a, t, o, eps, ws);
  if (d_eps) *d_eps = c + eps;
  return c.cwiseProduct(eps).sum() + 0.5 * eps.squaredNorm();
}

// The exact gradient of trainingLoss: trainingForward, then trainingBackward into zeros.
template <class Model>
Vector<double> parameterGradient(const Model& model, const Batch<double>& a, const std::vector<int>& t,
                                 const Batch<double>& o, const Batch<double>& c, Batch<double>& d_eps,
                                 typename Model::Workspace& ws) {
  trainingLoss(model, a, t, o, c, &d_eps);
  Batch<double> eps(a.rows(), a.cols());
  model.trainingForward(a, t, o, eps, ws);
  Vector<double> grad = Vector<double>::Zero(model.numParameters());
  model.trainingBackward(d_eps, grad, ws);
  return grad;
}

// d trainingLoss / d theta_k by central differences of step h, for every k in `coords`. The
// model's parameters are restored afterwards.
template <class Model>
std::vector<double> parameterGradientByCentralDifferences(Model& model, const Batch<double>& a,
                                                          const std::vector<int>& t, const Batch<double>& o,
                                                          const Batch<double>& c, double h,
                                                          const std::vector<Index>& coords) {
  const Vector<double> theta = model.parameters();
  Vector<double> shifted = theta;
  std::vector<double> fd;
  fd.reserve(coords.size());
  for (const Index k : coords) {
    shifted[k] = theta[k] + h;
    model.setParameters(shifted);
    const double up = trainingLoss(model, a, t, o, c);
    shifted[k] = theta[k] - h;
    model.setParameters(shifted);
    fd.push_back((up - trainingLoss(model, a, t, o, c)) / (2 * h));
    shifted[k] = theta[k];
  }
  model.setParameters(theta);
  return fd;
}

// The same for every parameter.
template <class Model>
Vector<double> parameterGradientByCentralDifferences(Model& model, const Batch<double>& a, const std::vector<int>& t,
                                                     const Batch<double>& o, const Batch<double>& c, double h) {
  std::vector<Index> all(static_cast<std::size_t>(model.numParameters()));
  for (Index k = 0; k < model.numParameters(); ++k) all[static_cast<std::size_t>(k)] = k;
  const std::vector<double> fd = parameterGradientByCentralDifferences(model, a, t, o, c, h, all);
  return Eigen::Map<const Vector<double>>(fd.data(), static_cast<Index>(fd.size()));
}

// Row i of the result is cot_i^T d eps_i / d a_i (the noise VJP) by central differences of step h
// in every column. Rows are independent, so shifting column j of every row at once gives row i's
// derivative.
template <class Model>
Batch<double> noiseVjpByCentralDifferences(const Model& model, const Batch<double>& a, int t, const Batch<double>& o,
                                           const Batch<double>& cot, double h) {
  typename Model::Workspace ws;
  Batch<double> plus(a.rows(), a.cols()), minus(a.rows(), a.cols()), fd(a.rows(), a.cols());
  for (Index j = 0; j < a.cols(); ++j) {
    Batch<double> shifted = a;
    shifted.col(j).array() += h;
    model.predictNoise(shifted, t, o, plus, ws);
    shifted.col(j).array() -= 2 * h;
    model.predictNoise(shifted, t, o, minus, ws);
    fd.col(j) = ((plus - minus).cwiseProduct(cot)).rowwise().sum() / (2 * h);
  }
  return fd;
}

}  // namespace dse::test
