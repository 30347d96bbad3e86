#pragma once
// The DDPM epsilon-prediction loss of a minibatch (Ho et al. 2020; the paper's Eq. 1 with
// lambda_t = 1), and its parameter gradient through a TrainableModel.
//
//   a_t,i = sqrt(alphaBar_{t_i}) a_0,i + sqrt(1 - alphaBar_{t_i}) eps_i
//   L     = w * sum_i || eps_i - eps_theta(a_t,i, o_i, t_i) ||^2
//
// The default weight w = 1 / (rows * actionDim) makes L the mean over entries, PyTorch's
// F.mse_loss(pred, noise). A trainer that splits a minibatch into chunks passes the weight of the
// whole minibatch to each chunk, so the chunk losses and gradients add up to the minibatch's.

#include <cmath>
#include <span>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/diffusion/noise_schedule.hpp"
#include "dse/error.hpp"
#include "dse/squared_norm.hpp"
#include "dse/training/trainable_model.hpp"

namespace dse {

template <TrainableModel M>
struct DdpmLossWorkspace {
  Batch<typename M::Scalar> noisy;     // a_t
  Batch<typename M::Scalar> residual;  // eps_theta - eps, then d L / d eps_theta
  typename M::TrainingWorkspace model;
};

// How the gradient reaches *grad: added to it, or written over it (a trainer's chunk, which then
// needs no zeroing; through the model's trainingBackwardInto where it has one, else zeroed and added).
enum class GradientWrite { kAdd, kOverwrite };

// Returns L for rows a0 (B x actionDim), obs (B x observationDim), steps t (B, each in [0, T)) and
// noise eps (B x actionDim). With `grad` non-null, adds d L / d theta to *grad (numParameters()
// entries), or writes it there with GradientWrite::kOverwrite (the same bits as adding it to
// zeros). weight <= 0 selects the default 1 / (B * actionDim). DimensionMismatch on wrong sizes,
// InvalidArgument for a step outside [0, T). Runs on the calling thread; distinct workspaces may be
// used from several threads at once.
template <TrainableModel M, NoiseSchedule S>
double ddpmLoss(const M& model, const S& schedule, ConstBatchRef<typename M::Scalar> a0,
                ConstBatchRef<typename M::Scalar> obs, std::span<const int> t, ConstBatchRef<typename M::Scalar> eps,
                DdpmLossWorkspace<M>& ws, Vector<typename M::Scalar>* grad = nullptr, double weight = 0.0,
                GradientWrite write = GradientWrite::kAdd) {
  using Scalar = typename M::Scalar;
  const Index rows = a0.rows(), cols = model.actionDim();
  if (a0.cols() != cols || eps.rows() != rows || eps.cols() != cols || static_cast<Index>(t.size()) != rows)
    throw DimensionMismatch(formatMessage("ddpmLoss: a0 is ", a0.rows(), " x ", a0.cols(), ", eps ", eps.rows(), " x ",
                                          eps.cols(), ", t has ", t.size(), " entries; expected B x ", cols,
                                          " twice and B steps"));
  if (grad && grad->size() != model.numParameters())
    throw DimensionMismatch(
        formatMessage("ddpmLoss: grad has ", grad->size(), " entries, expected ", model.numParameters()));
  if (rows == 0) {
    if (grad && write == GradientWrite::kOverwrite) grad->setZero();
    return 0.0;
  }
  if (weight <= 0.0) weight = 1.0 / (static_cast<double>(rows) * static_cast<double>(cols));
  const int num_steps = schedule.numTrainSteps();
  ws.noisy.resize(rows, cols);
  ws.residual.resize(rows, cols);
  for (Index i = 0; i < rows; ++i) {
    const int step = t[static_cast<std::size_t>(i)];
    if (step < 0 || step >= num_steps)
      throw InvalidArgument(formatMessage("ddpmLoss: t[", i, "] = ", step, " is outside [0, ", num_steps, ")"));
    const double alpha_bar = schedule.alphaBar(step);
    ws.noisy.row(i) = static_cast<Scalar>(std::sqrt(alpha_bar)) * a0.row(i) +
                      static_cast<Scalar>(std::sqrt(1.0 - alpha_bar)) * eps.row(i);
  }
  model.trainingForward(ws.noisy, t, obs, ws.residual, ws.model);
  ws.residual -= eps;
  const double loss = weight * squaredNormInDouble(ws.residual.data(), ws.residual.size());
  if (grad) {
    ws.residual *= static_cast<Scalar>(2.0 * weight);
    if (write == GradientWrite::kAdd) {
      model.trainingBackward(ws.residual, *grad, ws.model);
    } else if constexpr (requires { model.trainingBackwardInto(ws.residual, *grad, ws.model); }) {
      model.trainingBackwardInto(ws.residual, *grad, ws.model);
    } else {
      grad->setZero();
      model.trainingBackward(ws.residual, *grad, ws.model);
    }
  }
  return loss;
}

}  // namespace dse
