#include "dse/models/mlp_denoiser.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <string>
#include <vector>

#include "dse/testing/trainable_model_properties.hpp"
#include "dse/thread_pool.hpp"
#include "models/gradient_check.hpp"
#include "pool_runs.hpp"

namespace {

using dse::Batch;
using dse::Index;
using dse::MlpArchitecture;
using dse::MlpDenoiser;
using dse::Rng;
using dse::Vector;
using dse::test::maxAbs;
using dse::test::randomBatch;

static_assert(dse::ScoreModel<MlpDenoiser<float>>);
static_assert(dse::DifferentiableScoreModel<MlpDenoiser<double>>);
static_assert(dse::TrainableModel<MlpDenoiser<double>>);
static_assert(dse::LinearizingScoreModel<MlpDenoiser<float>>);

const MlpArchitecture kReference{32 * 7, 7, 256, 3, 64};
const MlpArchitecture kSmall{12, 3, 16, 3, 8};  // horizon 4 x dof 3, observation 3

// An independent evaluation of the reference definition, one row at a time, with plain loops and
// std::exp: x = [a, emb(t), o], h = SiLU(W x + b) ..., out = W h + b.
std::vector<double> naiveForward(const MlpDenoiser<double>& m, const double* a, double t, const double* o) {
  const MlpArchitecture& arch = m.architecture();
  std::vector<double> x;
  for (Index j = 0; j < arch.action_dim; ++j) x.push_back(a[j]);
  const Index half = arch.time_embedding / 2;
  std::vector<double> sines, cosines;
  for (Index k = 0; k < half; ++k) {
    const double f = std::exp(-std::log(10000.0) * static_cast<double>(k) / static_cast<double>(half));
    sines.push_back(std::sin(t * f));
    cosines.push_back(std::cos(t * f));
  }
  x.insert(x.end(), sines.begin(), sines.end());
  x.insert(x.end(), cosines.begin(), cosines.end());
  for (Index j = 0; j < arch.observation_dim; ++j) x.push_back(o[j]);
  for (Index l = 0; l <= arch.depth; ++l) {
    const auto w = m.weight(l);
    const auto b = m.bias(l);
    std::vector<double> y(static_cast<std::size_t>(w.rows()));
    for (Index r = 0; r < w.rows(); ++r) {
      double z = b[r];
      for (Index c = 0; c < w.cols(); ++c) z += w(r, c) * x[static_cast<std::size_t>(c)];
      y[static_cast<std::size_t>(r)] = l < arch.depth ? z / (1.0 + std::exp(-z)) : z;
    }
    x = std::move(y);
  }
  return x;
}

TEST(MlpArchitecture, ParameterCountOfTheReference) {
  // (295 + 1) * 256 + 2 * (256 + 1) * 256 + (256 + 1) * 224
  EXPECT_EQ(kReference.inputDim(), 295);
  EXPECT_EQ(kReference.numParameters(), 75776 + 2 * 65792 + 57568);
  EXPECT_EQ(MlpDenoiser<float>(kReference).numParameters(), 264928);
}

TEST(MlpArchitecture, RejectsInvalidHyperParameters) {
  const auto with = [](auto change) {
    MlpArchitecture a = kSmall;
    change(a);
    return a;
  };
  EXPECT_THROW(with([](auto& a) { a.time_embedding = 7; }).validate(), dse::InvalidArgument);
  EXPECT_THROW(with([](auto& a) { a.depth = 0; }).validate(), dse::InvalidArgument);
  EXPECT_THROW(with([](auto& a) { a.action_dim = 0; }).validate(), dse::InvalidArgument);
  EXPECT_THROW(with([](auto& a) { a.observation_dim = -1; }).validate(), dse::InvalidArgument);
  EXPECT_THROW(static_cast<void>(with([](auto& a) { a.width = Index{1} << 40; }).numParameters()),
               dse::InvalidArgument);
  EXPECT_THROW(MlpDenoiser<float>(with([](auto& a) { a.width = 0; })), dse::InvalidArgument);
  const std::vector<std::int64_t> values = kSmall.hyperParameters();
  EXPECT_EQ(MlpArchitecture::fromHyperParameters(values), kSmall);
  EXPECT_THROW(MlpArchitecture::fromHyperParameters(std::span(values).first(4)), dse::InvalidArgument);
}

TEST(MlpDenoiser, TimeEmbeddingMatchesItsFormula) {
  Vector<double> emb(64);
  dse::sinusoidalTimeEmbedding(37.0, emb);
  for (Index k = 0; k < 32; ++k) {
    const double f = std::pow(10000.0, -static_cast<double>(k) / 32.0);
    EXPECT_NEAR(emb[k], std::sin(37.0 * f), 1e-14) << k;
    EXPECT_NEAR(emb[32 + k], std::cos(37.0 * f), 1e-14) << k;
  }
  dse::sinusoidalTimeEmbedding(0.0, emb);
  EXPECT_EQ(emb.head(32).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_EQ(emb.tail(32).minCoeff(), 1.0);
  Vector<float> odd(7);
  EXPECT_THROW(dse::sinusoidalTimeEmbedding(1.0, odd), dse::DimensionMismatch);
}

TEST(MlpDenoiser, PredictNoiseEqualsTheNaiveReferenceInDouble) {
  for (const MlpArchitecture& arch : {kSmall, kReference, MlpArchitecture{5, 0, 9, 1, 4}}) {
    Rng rng(7);
    const MlpDenoiser<double> model(arch, rng);
    const Index rows = arch.width == 256 ? 5 : 70;  // 70 rows run as three chunks
    const Batch<double> a = randomBatch<double>(rows, arch.action_dim, 1);
    const Batch<double> o = randomBatch<double>(rows, arch.observation_dim, 2);
    Batch<double> eps(rows, arch.action_dim);
    MlpDenoiser<double>::Workspace ws;
    for (const int t : {0, 13, 99}) {
      model.predictNoise(a, t, o, eps, ws);
      double worst = 0.0;
      for (Index i = 0; i < rows; ++i) {
        const std::vector<double> ref = naiveForward(model, a.row(i).data(), t, o.row(i).data());
        for (Index j = 0; j < arch.action_dim; ++j)
          worst = std::max(worst, std::abs(eps(i, j) - ref[static_cast<std::size_t>(j)]));
      }
      EXPECT_LT(worst, 1e-12) << arch << " t = " << t;
      EXPECT_GT(maxAbs(eps), 0.01);  // the comparison is not between zeros
    }
  }
}

TEST(MlpDenoiser, UnconditionalModelAcceptsAnEmptyObservation) {
  const MlpArchitecture arch{6, 0, 8, 2, 4};
  Rng rng(3);
  const MlpDenoiser<double> model(arch, rng);
  const Batch<double> a = randomBatch<double>(4, 6, 5);
  Batch<double> eps(4, 6), eps_rows(4, 6);
  MlpDenoiser<double>::Workspace ws;
  model.predictNoise(a, 5, Batch<double>(0, 0), eps, ws);
  model.predictNoise(a, 5, Batch<double>(4, 0), eps_rows, ws);
  EXPECT_EQ(eps, eps_rows);
  const std::vector<double> ref = naiveForward(model, a.row(2).data(), 5, nullptr);
  for (Index j = 0; j < 6; ++j) EXPECT_NEAR(eps(2, j), ref[static_cast<std::size_t>(j)], 1e-13);
}

TEST(MlpDenoiser, FloatAgreesWithDouble) {
  Rng rng(11);
  const MlpDenoiser<double> model(kReference, rng);
  const MlpDenoiser<float> model_f = model.cast<float>();
  const Batch<double> a = randomBatch<double>(50, kReference.action_dim, 1);
  const Batch<double> o = randomBatch<double>(50, kReference.observation_dim, 2);
  Batch<double> eps(50, kReference.action_dim);
  Batch<float> eps_f(50, kReference.action_dim);
  MlpDenoiser<double>::Workspace ws;
  MlpDenoiser<float>::Workspace ws_f;
  model.predictNoise(a, 42, o, eps, ws);
  model_f.predictNoise(a.cast<float>(), 42, o.cast<float>(), eps_f, ws_f);
  const double diff = maxAbs(eps_f.cast<double>() - eps);
  EXPECT_LT(diff, 1e-5 * std::max(1.0, maxAbs(eps)));
  EXPECT_GT(diff, 0.0);  // float really ran in float
  EXPECT_EQ(model.cast<float>().cast<double>().parameters(), model.parameters().cast<float>().cast<double>());
}

TEST(MlpDenoiser, ExtremePreActivationsStayFiniteAndNormal) {
  Rng rng(5);
  MlpDenoiser<float> model(kSmall, rng);
  Vector<float> p = model.parameters();
  // First-layer biases of -1e4 and +1e4 alternately: every SiLU sees |z| ~ 1e4.
  const Index offset = kSmall.width * kSmall.inputDim();
  for (Index r = 0; r < kSmall.width; ++r) p[offset + r] = r % 2 == 0 ? -1e4f : 1e4f;
  model.setParameters(p);
  const Batch<float> a = randomBatch<float>(40, kSmall.action_dim, 1);
  const Batch<float> o = randomBatch<float>(40, kSmall.observation_dim, 2);
  Batch<float> eps(40, kSmall.action_dim), grad(40, kSmall.action_dim);
  MlpDenoiser<float>::Workspace ws;
  model.noiseVjp(a, 3, o, a, grad, ws);
  model.predictNoise(a, 3, o, eps, ws);
  EXPECT_TRUE(eps.allFinite());
  EXPECT_TRUE(grad.allFinite());
  for (const auto& h : ws.hidden)
    for (Index i = 0; i < h.size(); ++i) {
      const float x = h.data()[i];
      EXPECT_TRUE(x == 0.0f || std::abs(x) >= std::numeric_limits<float>::min()) << x;
    }
  for (const auto& h : ws.hidden) EXPECT_TRUE(h.allFinite());
  EXPECT_NEAR(ws.hidden[0](0, 0), -80.0f / (1.0f + std::exp(80.0f)), 1e-38f);  // held at z = -80
}

TEST(MlpDenoiser, NoiseVjpMatchesCentralDifferences) {
  Rng rng(21);
  const MlpDenoiser<double> model(kSmall, rng);
  const Index rows = 40, d = kSmall.action_dim;
  const Batch<double> a = randomBatch<double>(rows, d, 1);
  const Batch<double> o = randomBatch<double>(rows, kSmall.observation_dim, 2);
  const Batch<double> cot = randomBatch<double>(rows, d, 3);
  Batch<double> grad(rows, d);
  MlpDenoiser<double>::Workspace ws;
  model.noiseVjp(a, 17, o, cot, grad, ws);
  const Batch<double> fd = dse::test::noiseVjpByCentralDifferences(model, a, 17, o, cot, 1e-5);
  EXPECT_LT(maxAbs(grad - fd) / maxAbs(fd), 1e-6);
  EXPECT_GT(maxAbs(fd), 1e-2);
}

TEST(MlpDenoiser, NoiseVjpSpotCheckAtReferenceSize) {
  Rng rng(22);
  const MlpDenoiser<double> model(kReference, rng);
  const Index rows = 3, d = kReference.action_dim;
  const Batch<double> a = randomBatch<double>(rows, d, 4);
  const Batch<double> o = randomBatch<double>(rows, 7, 5);
  const Batch<double> cot = randomBatch<double>(rows, d, 6);
  Batch<double> grad(rows, d), plus(rows, d), minus(rows, d);
  MlpDenoiser<double>::Workspace ws;
  model.noiseVjp(a, 60, o, cot, grad, ws);
  Rng pick(9);
  const double h = 1e-5;
  for (int trial = 0; trial < 12; ++trial) {
    const auto j = static_cast<Index>(pick.below(static_cast<std::uint64_t>(d)));
    Batch<double> shifted = a;
    shifted.col(j).array() += h;
    model.predictNoise(shifted, 60, o, plus, ws);
    shifted.col(j).array() -= 2 * h;
    model.predictNoise(shifted, 60, o, minus, ws);
    for (Index i = 0; i < rows; ++i) {
      const double fd = (plus.row(i) - minus.row(i)).dot(cot.row(i)) / (2 * h);
      EXPECT_NEAR(grad(i, j), fd, 1e-6 * std::max(1.0, std::abs(fd))) << "row " << i << " column " << j;
    }
  }
}

TEST(MlpDenoiser, ParameterGradientMatchesCentralDifferences) {
  const MlpArchitecture arch{6, 2, 8, 2, 4};
  Rng rng(31);
  MlpDenoiser<double> model(arch, rng);
  const Index rows = 9;
  const Batch<double> a = randomBatch<double>(rows, 6, 1);
  const Batch<double> o = randomBatch<double>(rows, 2, 2);
  const Batch<double> c = randomBatch<double>(rows, 6, 3);
  const std::vector<int> t{0, 3, 99, 7, 7, 50, 1, 12, 64};
  MlpDenoiser<double>::Workspace ws;
  Batch<double> d_eps;
  const Vector<double> grad = dse::test::parameterGradient(model, a, t, o, c, d_eps, ws);
  const Vector<double> fd = dse::test::parameterGradientByCentralDifferences(model, a, t, o, c, 1e-6);
  EXPECT_LT((grad - fd).norm() / fd.norm(), 1e-6);
  EXPECT_LT(maxAbs(grad - fd), 1e-6 * maxAbs(fd));
  EXPECT_EQ(model.numParameters(), 8 * 13 + 8 * 9 + 6 * 9);  // every parameter was checked

  // Accumulates rather than overwrites.
  Vector<double> twice = grad;
  model.trainingBackward(d_eps, twice, ws);
  EXPECT_LT(maxAbs(twice - 2 * grad), 1e-12 * maxAbs(grad));
}

TEST(MlpDenoiser, ParameterGradientSpotCheckAtReferenceSize) {
  Rng rng(32);
  MlpDenoiser<double> model(kReference, rng);
  const Index rows = 4, d = kReference.action_dim;
  const Batch<double> a = randomBatch<double>(rows, d, 1);
  const Batch<double> o = randomBatch<double>(rows, 7, 2);
  const Batch<double> c = randomBatch<double>(rows, d, 3);
  const std::vector<int> t{2, 40, 41, 98};
  MlpDenoiser<double>::Workspace ws;
  Batch<double> d_eps;
  const Vector<double> grad = dse::test::parameterGradient(model, a, t, o, c, d_eps, ws);
  // A few coordinates in every weight block and bias of every layer.
  std::vector<Index> coords;
  Rng pick(4);
  Index offset = 0;
  for (Index l = 0; l <= kReference.depth; ++l) {
    const Index in = kReference.layerInputs(l), out = kReference.layerOutputs(l);
    for (int k = 0; k < 4; ++k)
      coords.push_back(offset + static_cast<Index>(pick.below(static_cast<std::uint64_t>(out * in))));
    coords.push_back(offset + out * in + static_cast<Index>(pick.below(static_cast<std::uint64_t>(out))));
    offset += out * (in + 1);
  }
  coords.push_back(kReference.action_dim + 5);  // an embedding column of W_0, row 0
  const std::vector<double> fd = dse::test::parameterGradientByCentralDifferences(model, a, t, o, c, 1e-5, coords);
  for (std::size_t i = 0; i < coords.size(); ++i)
    EXPECT_NEAR(grad[coords[i]], fd[i], 1e-6 * std::max(1.0, std::abs(fd[i]))) << "parameter " << coords[i];
}

TEST(MlpDenoiser, TrainingForwardWithOneStepEqualsPredictNoise) {
  Rng rng(8);
  const MlpDenoiser<double> model(kSmall, rng);
  const Batch<double> a = randomBatch<double>(10, 12, 1);
  const Batch<double> o = randomBatch<double>(10, 3, 2);
  Batch<double> eps(10, 12), eps_train(10, 12);
  MlpDenoiser<double>::Workspace ws;
  model.predictNoise(a, 33, o, eps, ws);
  model.trainingForward(a, std::vector<int>(10, 33), o, eps_train, ws);
  EXPECT_LT(maxAbs(eps - eps_train), 1e-13);
}

// A float through bfloat16 (ties to even), as the bfloat16 products round their inputs.
double bfloat16Of(double x) { return static_cast<float>(Eigen::bfloat16(static_cast<float>(x))); }

// One layer in long double from the model's own inputs: z = b + sum_c W(r, c) in(i, c), every
// factor rounded to bfloat16 or not; `magnitude` gets sum |b| + |W| |in|, the scale of the error.
Batch<double> layerOracle(const MlpDenoiser<float>& m, Index l, const Batch<double>& in, bool rounded,
                          Batch<double>* magnitude = nullptr) {
  const auto w = m.weight(l);
  const auto b = m.bias(l);
  Batch<double> z(in.rows(), w.rows());
  if (magnitude) magnitude->resize(in.rows(), w.rows());
  for (Index i = 0; i < in.rows(); ++i)
    for (Index r = 0; r < w.rows(); ++r) {
      long double s = b[r], a = std::fabs(b[r]);
      for (Index c = 0; c < w.cols(); ++c) {
        const long double p = rounded ? static_cast<long double>(bfloat16Of(w(r, c))) * bfloat16Of(in(i, c))
                                      : static_cast<long double>(w(r, c)) * in(i, c);
        s += p;
        a += std::fabs(p);
      }
      z(i, r) = static_cast<double>(s);
      if (magnitude) (*magnitude)(i, r) = static_cast<double>(a);
    }
  return z;
}

// With bfloat16 training products, each layer of trainingForward is the product of its input and
// weights rounded to bfloat16, summed in float: checked layer by layer from the model's own
// activations against a long-double oracle within float's rounding, where the float products differ
// from it by bfloat16's. predictNoise stays the float network to the bit, and turning the products
// off gives trainingForward's float bits back.
TEST(MlpDenoiser, Bfloat16TrainingProductsRoundEveryProductsInputs) {
  const MlpArchitecture arch{24, 3, 64, 2, 8};
  Rng rng(31);
  MlpDenoiser<float> model(arch, rng);
  const Index rows = 37;
  const Batch<float> a = randomBatch<float>(rows, 24, 5), o = randomBatch<float>(rows, 3, 6);
  std::vector<int> t(static_cast<std::size_t>(rows));
  for (Index i = 0; i < rows; ++i) t[static_cast<std::size_t>(i)] = static_cast<int>(7 * i % 50);
  Batch<float> eps_float(rows, 24), eps(rows, 24), eps_again(rows, 24), noise_float(rows, 24), noise(rows, 24);
  MlpDenoiser<float>::Workspace ws;
  model.predictNoise(a, 9, o, noise_float, ws);
  model.trainingForward(a, t, o, eps_float, ws);
  model.setBfloat16TrainingProducts(true);
  ASSERT_TRUE(model.bfloat16TrainingProducts());
  model.trainingForward(a, t, o, eps, ws);
  Batch<double> in(rows, arch.action_dim + arch.time_embedding + arch.observation_dim);
  in << a.cast<double>(), ws.embeddings.topRows(rows).cast<double>(), o.cast<double>();
  double worst_rounded = 0.0, worst_unrounded = 0.0;
  for (Index l = 0; l <= arch.depth; ++l) {
    Batch<double> magnitude;
    const Batch<double> z = layerOracle(model, l, in, true, &magnitude), z_float = layerOracle(model, l, in, false);
    const auto silu = [&](double v) { return l < arch.depth ? v / (1.0 + std::exp(-v)) : v; };
    const Batch<double> out = l < arch.depth
                                  ? Batch<double>(ws.hidden[static_cast<std::size_t>(l)].topRows(rows).cast<double>())
                                  : Batch<double>(eps.cast<double>());
    for (Index i = 0; i < rows; ++i)
      for (Index r = 0; r < z.cols(); ++r) {
        const double scale = magnitude(i, r) + 1e-30;
        worst_rounded = std::max(worst_rounded, std::fabs(out(i, r) - silu(z(i, r))) / scale);
        worst_unrounded = std::max(worst_unrounded, std::fabs(out(i, r) - silu(z_float(i, r))) / scale);
      }
    in = out;
  }
  EXPECT_LT(worst_rounded, 2e-6);    // float's rounding of the sums and of SiLU
  EXPECT_GT(worst_unrounded, 1e-3);  // bfloat16's of the inputs: the products are rounded
  model.predictNoise(a, 9, o, noise, ws);
  EXPECT_EQ(std::memcmp(noise.data(), noise_float.data(), sizeof(float) * noise.size()), 0);
  model.setBfloat16TrainingProducts(false);
  model.trainingForward(a, t, o, eps_again, ws);
  EXPECT_EQ(std::memcmp(eps_again.data(), eps_float.data(), sizeof(float) * eps.size()), 0);
}

// trainingBackward with bfloat16 products: the reverse pass's products (the cotangent times each
// layer's W) rounded as the forward's, the weight gradients dz^T x in float. Against a long-double
// oracle of exactly that, from the model's own forward activations, block by block; the float
// backward differs from the oracle by bfloat16's rounding. Parameters set while the products are on
// repack the bfloat16 copy: the gradient is that of a model built with them.
TEST(MlpDenoiser, Bfloat16TrainingGradientRoundsTheReversePassProducts) {
  const MlpArchitecture arch{24, 3, 64, 2, 8};
  Rng rng(32);
  MlpDenoiser<float> model(arch, rng);
  Rng other_rng(33);
  const MlpDenoiser<float> initial(arch, other_rng);
  model.setBfloat16TrainingProducts(true);
  model.setParameters(initial.parameters());  // repacks the bfloat16 copy from these parameters
  const Index rows = 29, depth = arch.depth;
  const Batch<float> a = randomBatch<float>(rows, 24, 7), o = randomBatch<float>(rows, 3, 8);
  const Batch<float> d_eps = randomBatch<float>(rows, 24, 9);
  const std::vector<int> t(static_cast<std::size_t>(rows), 17);
  Batch<float> eps(rows, 24);
  MlpDenoiser<float>::Workspace ws;
  Vector<float> grad(model.numParameters()), grad_float(model.numParameters());
  model.trainingForward(a, t, o, eps, ws);
  model.trainingBackwardInto(d_eps, grad, ws);
  // Each layer's input in the last forward pass.
  const auto layer_inputs = [&] {
    std::vector<Batch<double>> in{Batch<double>(rows, arch.action_dim + arch.time_embedding + arch.observation_dim)};
    in[0] << a.cast<double>(), ws.embeddings.topRows(rows).cast<double>(), o.cast<double>();
    for (Index l = 0; l < depth; ++l) in.push_back(ws.hidden[static_cast<std::size_t>(l)].topRows(rows).cast<double>());
    return in;
  };
  const std::vector<Batch<double>> inputs_bf16 = layer_inputs();
  // The oracle's gradient from the layers' inputs, rounding every product (but dz^T x) or none.
  const auto oracle = [&](const std::vector<Batch<double>>& inputs, bool rounded) {
    std::vector<Batch<double>> blocks;  // per layer: [W gradient (out x in), b gradient as a last column]
    Batch<double> dz = d_eps.cast<double>();
    for (Index l = depth; l >= 0; --l) {
      if (l < depth) {  // dz = (dz_{l+1} W_{l+1}) * SiLU'(z_l), z_l from the model's own inputs
        const auto w = model.weight(l + 1);
        const Batch<double> zl = layerOracle(model, l, inputs[static_cast<std::size_t>(l)], rounded);
        Batch<double> next(rows, w.cols());
        for (Index i = 0; i < rows; ++i)
          for (Index c = 0; c < w.cols(); ++c) {
            long double s = 0.0L;
            for (Index r = 0; r < w.rows(); ++r)
              s += rounded ? static_cast<long double>(bfloat16Of(static_cast<float>(dz(i, r)))) * bfloat16Of(w(r, c))
                           : static_cast<long double>(dz(i, r)) * w(r, c);
            const double sigma = 1.0 / (1.0 + std::exp(-zl(i, c)));
            next(i, c) = static_cast<double>(s) * sigma * (1.0 + zl(i, c) * (1.0 - sigma));
          }
        dz = next;
      }
      const Batch<double>& x = inputs[static_cast<std::size_t>(l)];
      Batch<double> block(dz.cols(), x.cols() + 1);
      block.leftCols(x.cols()) = dz.transpose() * x;
      block.col(x.cols()) = dz.colwise().sum().transpose();
      blocks.insert(blocks.begin(), block);
    }
    return blocks;
  };
  const auto model_blocks = [&](const Vector<float>& g) {
    std::vector<Batch<double>> blocks;
    Index offset = 0;
    for (Index l = 0; l <= depth; ++l) {
      const Index out = model.weight(l).rows(), in = model.weight(l).cols();
      Batch<double> block(out, in + 1);
      for (Index r = 0; r < out; ++r)
        for (Index c = 0; c < in; ++c) block(r, c) = g[offset + r * in + c];
      for (Index r = 0; r < out; ++r) block(r, in) = g[offset + out * in + r];
      offset += out * in + out;
      blocks.push_back(block);
    }
    return blocks;
  };
  model.setBfloat16TrainingProducts(false);
  model.trainingForward(a, t, o, eps, ws);
  model.trainingBackwardInto(d_eps, grad_float, ws);
  const std::vector<Batch<double>> rounded = oracle(inputs_bf16, true), unrounded = oracle(layer_inputs(), false);
  const std::vector<Batch<double>> ours = model_blocks(grad), ours_float = model_blocks(grad_float);
  for (Index l = 0; l < depth; ++l) {  // the output layer's gradient takes no reverse-pass product
    const auto i = static_cast<std::size_t>(l);
    const double error = (ours[i] - rounded[i]).norm() / rounded[i].norm();
    const double float_error = (ours_float[i] - rounded[i]).norm() / rounded[i].norm();
    EXPECT_LT(error, 2e-4) << "layer " << l;
    EXPECT_GT(float_error, 5 * error + 5e-4) << "layer " << l;
    EXPECT_LT((ours_float[i] - unrounded[i]).norm() / unrounded[i].norm(), 1e-4) << "layer " << l;
  }
  const auto last = static_cast<std::size_t>(depth);
  EXPECT_LT((ours[last] - rounded[last]).norm() / rounded[last].norm(), 1e-5);
}

TEST(MlpDenoiser, BitIdenticalForAnyThreadCount) {
  Rng rng(12);
  const MlpDenoiser<float> model(kReference, rng);
  const Batch<float> a = randomBatch<float>(150, kReference.action_dim, 1);
  const Batch<float> o = randomBatch<float>(150, 7, 2);
  Batch<float> eps1(150, kReference.action_dim), eps2 = eps1, vjp1 = eps1, vjp2 = eps1;
  MlpDenoiser<float>::Workspace ws;
  bool dispatched = false;
  dse::test::noiseAndVjpOnPool(1, model, a, 9, o, eps1, vjp1, ws);
  dse::test::noiseAndVjpOnPool(2, model, a, 9, o, eps2, vjp2, ws, &dispatched);
  EXPECT_TRUE(dispatched) << "the two-thread pool ran nothing";
  EXPECT_EQ(std::memcmp(eps1.data(), eps2.data(), sizeof(float) * eps1.size()), 0);
  EXPECT_EQ(std::memcmp(vjp1.data(), vjp2.data(), sizeof(float) * vjp1.size()), 0);
}

// The VJP from a linearization is noiseVjp's to the bit, whatever the workspace did since the
// recording, for a batch of several row chunks, on a two-thread pool.
template <class Scalar>
void expectLinearizedVjpIsNoiseVjp(const MlpArchitecture& arch) {
  Rng rng(31);
  const MlpDenoiser<Scalar> model(arch, rng);
  const Index rows = 75, d = arch.action_dim;
  const Batch<Scalar> a = randomBatch<Scalar>(rows, d, 1), other = randomBatch<Scalar>(rows, d, 4);
  const Batch<Scalar> o = randomBatch<Scalar>(rows, arch.observation_dim, 2);
  const Batch<Scalar> cot = randomBatch<Scalar>(rows, d, 3);
  Batch<Scalar> eps(rows, d), eps_recorded(rows, d), expected(rows, d), grad(rows, d);
  typename MlpDenoiser<Scalar>::Workspace ws, fresh;
  typename MlpDenoiser<Scalar>::Linearization lin;
  bool dispatched = false;
  dse::test::onPool(
      2,
      [&] {
        model.predictNoise(a, 17, o, eps, ws);
        model.noiseVjp(a, 17, o, cot, expected, ws);
        model.predictNoise(a, 17, o, eps_recorded, ws, lin);
        model.predictNoise(other, 40, o, eps, ws);  // the workspace moves on; lin must not depend on it
        model.noiseVjp(lin, a, 17, o, cot, grad, fresh);
        return 0;
      },
      &dispatched);
  EXPECT_TRUE(dispatched);
  model.predictNoise(a, 17, o, eps, ws);
  EXPECT_EQ(std::memcmp(eps.data(), eps_recorded.data(), sizeof(Scalar) * eps.size()), 0);
  EXPECT_EQ(std::memcmp(grad.data(), expected.data(), sizeof(Scalar) * grad.size()), 0);
  // The comparison can fail: the VJP at another point differs.
  model.noiseVjp(other, 40, o, cot, grad, ws);
  EXPECT_GT(maxAbs(grad - expected), 1e-3);
}

TEST(MlpDenoiser, VjpFromALinearizationIsNoiseVjpBitForBit) {
  expectLinearizedVjpIsNoiseVjp<float>(kReference);
  expectLinearizedVjpIsNoiseVjp<double>(kSmall);
}

TEST(MlpDenoiser, VjpFromALinearizationOfAnotherCallIsRejected) {
  Rng rng(32);
  const MlpDenoiser<double> model(kSmall, rng);
  const Batch<double> a = randomBatch<double>(10, 12, 1), o = randomBatch<double>(10, 3, 2);
  Batch<double> eps(10, 12), grad(10, 12);
  MlpDenoiser<double>::Workspace ws;
  MlpDenoiser<double>::Linearization lin;
  EXPECT_THROW(model.noiseVjp(lin, a, 5, o, a, grad, ws), dse::InvalidArgument);  // never recorded
  model.predictNoise(a, 5, o, eps, ws, lin);
  EXPECT_NO_THROW(model.noiseVjp(lin, a, 5, o, a, grad, ws));
  EXPECT_THROW(model.noiseVjp(lin, a, 6, o, a, grad, ws), dse::InvalidArgument);  // another step
  EXPECT_THROW(model.noiseVjp(lin, a.topRows(4), 5, o.topRows(4), a.topRows(4), grad.topRows(4), ws),
               dse::InvalidArgument);  // another batch
  const MlpDenoiser<double> wider(MlpArchitecture{12, 3, 32, 3, 8}, rng);
  EXPECT_THROW(wider.noiseVjp(lin, a, 5, o, a, grad, ws), dse::InvalidArgument);  // another model's
}

TEST(MlpDenoiser, WorkspaceIsReusedWithoutReallocation) {
  Rng rng(13);
  const MlpDenoiser<float> model(kSmall, rng);
  const Batch<float> a = randomBatch<float>(64, 12, 1);
  const Batch<float> o = randomBatch<float>(64, 3, 2);
  Batch<float> eps(64, 12), grad(64, 12);
  MlpDenoiser<float>::Workspace ws;
  model.noiseVjp(a, 1, o, a, grad, ws);
  std::vector<const float*> storage;
  for (const auto& m : ws.hidden) storage.push_back(m.data());
  for (const auto& m : ws.sigmoid) storage.push_back(m.data());
  for (const auto& m : ws.back) storage.push_back(m.data());
  model.predictNoise(a, 2, o, eps, ws);
  model.noiseVjp(a.topRows(20), 3, o.topRows(20), a.topRows(20), grad.topRows(20), ws);
  model.noiseVjp(a, 4, o, a, grad, ws);
  std::vector<const float*> after;
  for (const auto& m : ws.hidden) after.push_back(m.data());
  for (const auto& m : ws.sigmoid) after.push_back(m.data());
  for (const auto& m : ws.back) after.push_back(m.data());
  EXPECT_EQ(storage, after);
}

TEST(MlpDenoiser, InitialisationIsPyTorchsUniformAndSeeded) {
  Rng rng_a(5), rng_b(5), rng_c(6);
  const MlpDenoiser<double> a(kReference, rng_a), b(kReference, rng_b), c(kReference, rng_c);
  EXPECT_EQ(a.parameters(), b.parameters());
  EXPECT_NE(a.parameters(), c.parameters());
  for (Index l = 0; l <= kReference.depth; ++l) {
    const double bound = 1.0 / std::sqrt(static_cast<double>(kReference.layerInputs(l)));
    const auto w = a.weight(l);
    EXPECT_LE(maxAbs(w), bound);
    EXPECT_LE(maxAbs(a.bias(l)), bound);
    // Uniform on [-bound, bound): mean 0, variance bound^2 / 3 (tens of thousands of draws).
    const double mean = w.mean();
    const double var = (w.array() - mean).square().mean();
    EXPECT_NEAR(mean, 0.0, 0.02 * bound);
    EXPECT_NEAR(var / (bound * bound / 3.0), 1.0, 0.03);
  }
}

TEST(MlpDenoiser, RejectsBadArguments) {
  Rng rng(1);
  const MlpDenoiser<double> model(kSmall, rng);
  EXPECT_TRUE(dse::testing::trainableModelRejectsBadArguments(model));
  EXPECT_THROW(static_cast<void>(model.weight(4)), dse::InvalidArgument);
}

// The contract fails on a model that takes non-finite parameters without a word.
struct AcceptsNan : MlpDenoiser<double> {
  using MlpDenoiser<double>::MlpDenoiser;
  void setParameters(const Eigen::Ref<const Vector<double>>& p) {
    if (p.size() == numParameters() && p.hasNaN()) return;
    MlpDenoiser<double>::setParameters(p);
  }
};

TEST(MlpDenoiser, TheArgumentContractFailsOnAModelThatTakesNan) {
  Rng rng(1);
  const AcceptsNan model(kSmall, rng);
  const ::testing::AssertionResult r = dse::testing::trainableModelRejectsBadArguments(model);
  EXPECT_FALSE(r);
  EXPECT_NE(std::string(r.message()).find("setParameters with a NaN: no error"), std::string::npos) << r.message();
}

// setParameters checks and copies in segments on the pool: with non-finite entries in several
// segments it names the first one, whichever thread finds it, and leaves the model unchanged.
TEST(MlpDenoiser, SetParametersNamesTheFirstNonFiniteEntryOnAnyPool) {
  const MlpArchitecture reference{224, 7, 256, 3, 64};  // 265 k parameters: 9 segments
  Rng rng(12);
  MlpDenoiser<float> model(reference, rng);
  const Vector<float> before = model.parameters();
  Vector<float> bad = before;
  bad[200000] = std::numeric_limits<float>::quiet_NaN();
  bad[40000] = std::numeric_limits<float>::infinity();
  bad[250000] = std::numeric_limits<float>::quiet_NaN();
  for (const int threads : {1, 2}) {
    dse::ThreadPool pool(threads);
    const dse::ThreadPoolScope scope(&pool);
    try {
      model.setParameters(bad);
      ADD_FAILURE() << "no exception";
    } catch (const dse::InvalidArgument& e) {
      EXPECT_NE(std::string(e.what()).find("parameter 40000 = inf"), std::string::npos) << e.what();
    }
    EXPECT_EQ(std::memcmp(model.parameters().data(), before.data(), sizeof(float) * before.size()), 0);
    Vector<float> good = before;
    good[123456] = 0.5f;
    model.setParameters(good);
    EXPECT_EQ(model.parameters(), good);
    model.setParameters(before);
  }
}

}  // namespace
