#include "dse/models/dit_denoiser.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <numbers>
#include <vector>

#include "dse/testing/score_model_properties.hpp"
#include "dse/testing/trainable_model_properties.hpp"
#include "dse/thread_pool.hpp"
#include "models/gradient_check.hpp"
#include "models/naive_reference.hpp"
#include "pool_runs.hpp"

namespace {

using dse::Batch;
using dse::DitArchitecture;
using dse::DitDenoiser;
using dse::Index;
using dse::Rng;
using dse::Vector;
using dse::test::maxAbs;
using dse::test::randomBatch;

static_assert(dse::ScoreModel<DitDenoiser<float>>);
static_assert(dse::DifferentiableScoreModel<DitDenoiser<double>>);
static_assert(dse::TrainableModel<DitDenoiser<double>>);

// horizon 5 x dof 3, observation 3, hidden 16, depth 2, 2 heads of 8, MLP 64, embedding 8.
const DitArchitecture kSmall{5, 3, 3, 16, 2, 2, 4, 8};
// The benchmark's shape: horizon 32 x dof 7, observation 7, default size.
const DitArchitecture kDefault{32, 7, 7};

// A model with every parameter N(0, scale^2): the zero-initialised modulations and output layer
// would otherwise make most of the network invisible to the checks.
template <class Scalar>
DitDenoiser<Scalar> perturbedModel(const DitArchitecture& arch, std::uint64_t seed, double scale = 0.3) {
  DitDenoiser<Scalar> model(arch);
  Rng rng(seed);
  Vector<Scalar> p(model.numParameters());
  for (Index i = 0; i < p.size(); ++i) p[i] = static_cast<Scalar>(scale * rng.normal());
  model.setParameters(p);
  return model;
}

// ---------------------------------------------------------------------------------------------
// An independent evaluation of the documented definition for one sample: plain loops over
// std::vector, parameters read by walking the documented layout, std::exp / std::tanh.
class NaiveDit {
 public:
  using Vec = std::vector<double>;
  using Mat = std::vector<Vec>;  // tokens x features

  NaiveDit(const DitArchitecture& arch, const Vector<double>& theta) : a_(arch), theta_(theta) {}

  Vec operator()(const double* action, double t, const double* obs) {
    at_ = 0;
    const Index c = a_.hidden, d = a_.dof, e = a_.time_embedding, o = a_.observation_dim, r = a_.mlp_ratio * c;
    const double* wx = take(c * d);
    const double* bx = take(c);
    const double* wt1 = take(c * e);
    const double* bt1 = take(c);
    const double* wt2 = take(c * c);
    const double* bt2 = take(c);
    const double* wo = take(c * o);
    // Condition.
    Vec h = affine(wt1, bt1, sinusoid(t, e), c);
    for (double& v : h) v = silu(v);
    Vec cond = affine(wt2, bt2, h, c);
    for (Index j = 0; j < c; ++j)
      for (Index k = 0; k < o; ++k) cond[j] += wo[j * o + k] * obs[k];
    Vec s = cond;
    for (double& v : s) v = silu(v);
    // Tokens.
    Mat x(static_cast<std::size_t>(a_.horizon));
    for (Index k = 0; k < a_.horizon; ++k) {
      x[k] = affine(wx, bx, Vec(action + k * d, action + (k + 1) * d), c);
      const Vec p = sinusoid(static_cast<double>(k), c);
      for (Index j = 0; j < c; ++j) x[k][j] += p[j];
    }
    for (Index l = 0; l < a_.depth; ++l) {
      const double* wqkv = take(3 * c * c);
      const double* bqkv = take(3 * c);
      const double* wproj = take(c * c);
      const double* bproj = take(c);
      const double* w1 = take(r * c);
      const double* b1 = take(r);
      const double* w2 = take(c * r);
      const double* b2 = take(c);
      const double* wm = take(6 * c * c);
      const double* bm = take(6 * c);
      const Vec mod = affine(wm, bm, s, 6 * c);
      // Attention.
      Mat qkv;
      for (const Vec& xk : x) qkv.push_back(affine(wqkv, bqkv, modulate(norm(xk), mod, 0), 3 * c));
      const Index heads = a_.heads, hd = c / heads, n = a_.horizon;
      Mat att(static_cast<std::size_t>(n), Vec(static_cast<std::size_t>(c), 0.0));
      for (Index hh = 0; hh < heads; ++hh)
        for (Index i = 0; i < n; ++i) {
          Vec score(static_cast<std::size_t>(n));
          for (Index j = 0; j < n; ++j) {
            double dot = 0.0;
            for (Index q = 0; q < hd; ++q) dot += qkv[i][hh * hd + q] * qkv[j][c + hh * hd + q];
            score[j] = dot / std::sqrt(static_cast<double>(hd));
          }
          double top = score[0];
          for (double v : score) top = std::max(top, v);
          double total = 0.0;
          for (double& v : score) total += (v = std::exp(v - top));
          for (Index j = 0; j < n; ++j)
            for (Index q = 0; q < hd; ++q) att[i][hh * hd + q] += score[j] / total * qkv[j][2 * c + hh * hd + q];
        }
      for (Index k = 0; k < n; ++k) {
        const Vec y = affine(wproj, bproj, att[k], c);
        for (Index j = 0; j < c; ++j) x[k][j] += mod[2 * c + j] * y[j];
      }
      // MLP.
      for (Vec& xk : x) {
        Vec hidden = affine(w1, b1, modulate(norm(xk), mod, 3 * c), r);
        for (double& v : hidden)
          v = 0.5 * v * (1.0 + std::tanh(std::sqrt(2.0 / std::numbers::pi) * (v + 0.044715 * v * v * v)));
        const Vec y = affine(w2, b2, hidden, c);
        for (Index j = 0; j < c; ++j) xk[j] += mod[5 * c + j] * y[j];
      }
    }
    const double* wout = take(d * c);
    const double* bout = take(d);
    const double* wf = take(2 * c * c);
    const double* bf = take(2 * c);
    EXPECT_EQ(at_, theta_.size());  // the layout was walked to its end
    const Vec mod = affine(wf, bf, s, 2 * c);
    Vec out;
    for (const Vec& xk : x) {
      const Vec y = affine(wout, bout, modulate(norm(xk), mod, 0), d);
      out.insert(out.end(), y.begin(), y.end());
    }
    return out;
  }

 private:
  const double* take(Index n) {
    const double* p = theta_.data() + at_;
    at_ += n;
    return p;
  }
  static double silu(double z) { return z / (1.0 + std::exp(-z)); }
  static Vec sinusoid(double t, Index size) {
    const Index half = size / 2;
    Vec v(static_cast<std::size_t>(size));
    for (Index k = 0; k < half; ++k) {
      const double f = std::pow(10000.0, -static_cast<double>(k) / static_cast<double>(half));
      v[k] = std::sin(t * f);
      v[half + k] = std::cos(t * f);
    }
    return v;
  }
  static Vec affine(const double* w, const double* b, const Vec& x, Index out) {
    Vec y(static_cast<std::size_t>(out));
    for (Index i = 0; i < out; ++i) {
      double z = b ? b[i] : 0.0;
      for (std::size_t j = 0; j < x.size(); ++j)
        z += w[i * static_cast<Index>(x.size()) + static_cast<Index>(j)] * x[j];
      y[i] = z;
    }
    return y;
  }
  static Vec norm(const Vec& v) {
    double mean = 0.0, var = 0.0;
    for (double x : v) mean += x;
    mean /= static_cast<double>(v.size());
    for (double x : v) var += (x - mean) * (x - mean);
    var /= static_cast<double>(v.size());
    Vec y;
    for (double x : v) y.push_back((x - mean) / std::sqrt(var + 1e-6));
    return y;
  }
  static Vec modulate(const Vec& v, const Vec& mod, std::size_t shift) {
    Vec y(v.size());
    for (std::size_t j = 0; j < v.size(); ++j) y[j] = v[j] * (1.0 + mod[shift + v.size() + j]) + mod[shift + j];
    return y;
  }

  DitArchitecture a_;
  const Vector<double>& theta_;
  Index at_ = 0;
};

// ---------------------------------------------------------------------------------------------

TEST(DitArchitecture, ParameterCountAndValidation) {
  // token 128 (7 + 1), time 128 (64 + 1) + 128 (128 + 1), obs 128 x 7,
  // 4 blocks of 384 x 129 + 128 x 129 + 512 x 129 + 128 x 513 + 768 x 129, final 7 x 129 + 256 x 129.
  const Index block = 384 * 129 + 128 * 129 + 512 * 129 + 128 * 513 + 768 * 129;
  EXPECT_EQ(block, 296832);
  EXPECT_EQ(kDefault.numParameters(), 1024 + 8320 + 16512 + 896 + 4 * block + 903 + 33024);
  EXPECT_EQ(DitDenoiser<float>(kDefault).numParameters(), 1248007);
  EXPECT_EQ(kDefault.actionDim(), 224);
  EXPECT_EQ(kDefault.headDim(), 32);

  const auto with = [](auto change) {
    DitArchitecture a = kSmall;
    change(a);
    return a;
  };
  EXPECT_THROW(with([](auto& a) { a.heads = 3; }).validate(), dse::InvalidArgument);  // 3 does not divide 16
  EXPECT_THROW(with([](auto& a) { a.heads = 0; }).validate(), dse::InvalidArgument);
  EXPECT_THROW(with([](auto& a) {
                 a.hidden = 15;
                 a.heads = 5;
               }).validate(),
               dse::InvalidArgument);  // odd
  EXPECT_THROW(with([](auto& a) { a.horizon = 0; }).validate(), dse::InvalidArgument);
  EXPECT_THROW(with([](auto& a) { a.dof = 0; }).validate(), dse::InvalidArgument);
  EXPECT_THROW(with([](auto& a) { a.observation_dim = -1; }).validate(), dse::InvalidArgument);
  EXPECT_THROW(with([](auto& a) { a.depth = 0; }).validate(), dse::InvalidArgument);
  EXPECT_THROW(with([](auto& a) { a.mlp_ratio = 0; }).validate(), dse::InvalidArgument);
  EXPECT_THROW(with([](auto& a) { a.time_embedding = 9; }).validate(), dse::InvalidArgument);
  EXPECT_THROW(static_cast<void>(with([](auto& a) { a.hidden = Index{1} << 40; }).numParameters()),
               dse::InvalidArgument);
  EXPECT_THROW(DitDenoiser<double>(with([](auto& a) { a.heads = 7; })), dse::InvalidArgument);
  try {
    with([](auto& a) { a.heads = 3; }).validate();
  } catch (const dse::InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("heads = 3"), std::string::npos) << e.what();
  }
  const std::vector<std::int64_t> values = kSmall.hyperParameters();
  EXPECT_EQ(values, (std::vector<std::int64_t>{5, 3, 3, 16, 2, 2, 4, 8}));
  EXPECT_EQ(DitArchitecture::fromHyperParameters(values), kSmall);
  EXPECT_THROW(DitArchitecture::fromHyperParameters(std::span(values).first(7)), dse::InvalidArgument);
}

TEST(DitDenoiser, PredictNoiseEqualsTheNaiveReferenceInDouble) {
  const DitArchitecture unconditional{4, 2, 0, 12, 3, 3, 2, 6};
  const DitArchitecture one_token{1, 4, 2, 8, 1, 1, 1, 4};
  for (const DitArchitecture& arch : {kSmall, unconditional, one_token}) {
    const DitDenoiser<double> model = perturbedModel<double>(arch, 7);
    const Index rows = 120;  // kSmall: 51 samples per chunk, so three chunks
    const Batch<double> a = randomBatch<double>(rows, arch.actionDim(), 1);
    const Batch<double> o = randomBatch<double>(rows, arch.observation_dim, 2);
    Batch<double> eps(rows, arch.actionDim());
    DitDenoiser<double>::Workspace ws;
    NaiveDit naive(arch, model.parameters());
    for (const int t : {0, 13, 99}) {
      const double worst = dse::test::worstAgainstNaive(model, naive, a, t, o, eps, ws, 7);
      EXPECT_LT(worst, 1e-12) << arch << " t = " << t;
      EXPECT_GT(maxAbs(eps), 0.1);  // the comparison is not between zeros
    }
  }
}

TEST(DitDenoiser, FreshModelPredictsExactlyZero) {
  Rng rng(3);
  const DitDenoiser<float> model(kSmall, rng);
  const Batch<float> a = randomBatch<float>(9, 15, 1, 3.0);
  const Batch<float> o = randomBatch<float>(9, 3, 2);
  Batch<float> eps = Batch<float>::Constant(9, 15, 1.0f), grad = eps;
  DitDenoiser<float>::Workspace ws;
  model.predictNoise(a, 40, o, eps, ws);
  model.noiseVjp(a, 40, o, a, grad, ws);
  EXPECT_EQ(maxAbs(eps), 0.0f);
  EXPECT_EQ(maxAbs(grad), 0.0f);
}

TEST(DitDenoiser, FloatAgreesWithDouble) {
  const DitDenoiser<double> model = perturbedModel<double>(kDefault, 11, 0.05);
  const DitDenoiser<float> model_f = model.cast<float>();
  const Batch<double> a = randomBatch<double>(20, kDefault.actionDim(), 1);
  const Batch<double> o = randomBatch<double>(20, 7, 2);
  Batch<double> eps(20, kDefault.actionDim());
  Batch<float> eps_f(20, kDefault.actionDim());
  DitDenoiser<double>::Workspace ws;
  DitDenoiser<float>::Workspace ws_f;
  model.predictNoise(a, 42, o, eps, ws);
  model_f.predictNoise(a.cast<float>(), 42, o.cast<float>(), eps_f, ws_f);
  const double diff = maxAbs(eps_f.cast<double>() - eps);
  EXPECT_LT(diff, 1e-5 * std::max(1.0, maxAbs(eps))) << diff;
  EXPECT_GT(diff, 0.0);  // float really ran in float
  EXPECT_GT(maxAbs(eps), 0.1);
}

TEST(DitDenoiser, BatchEqualsRowByRow) {
  const DitDenoiser<double> model = perturbedModel<double>(kSmall, 4);
  const Index rows = 60;
  const Batch<double> a = randomBatch<double>(rows, 15, 1), o = randomBatch<double>(rows, 3, 2);
  Batch<double> eps(rows, 15), one(1, 15);
  DitDenoiser<double>::Workspace ws, ws_row;
  model.predictNoise(a, 5, o, eps, ws);
  double worst = 0.0;
  for (Index i = 0; i < rows; ++i) {
    model.predictNoise(a.row(i), 5, o.row(i), one, ws_row);
    worst = std::max(worst, maxAbs(one - eps.row(i)));
  }
  EXPECT_LT(worst, 1e-13);
}

TEST(DitDenoiser, ScoreModelPropertiesHold) {
  const DitDenoiser<double> model = perturbedModel<double>(kSmall, 5);
  dse::testing::ScoreModelCheckOptions options;
  options.batch = 7;
  options.steps = {0, 50, 99};
  EXPECT_TRUE(dse::testing::scoreModelPropertiesHold(model, options));
  const DitDenoiser<float> model_f = model.cast<float>();
  options.check_vjp = false;  // central differences need double
  EXPECT_TRUE(dse::testing::scoreModelPropertiesHold(model_f, options));
}

TEST(DitDenoiser, NoiseVjpMatchesCentralDifferences) {
  const DitDenoiser<double> model = perturbedModel<double>(kSmall, 21);
  const Index rows = 6, d = kSmall.actionDim();
  const Batch<double> a = randomBatch<double>(rows, d, 1);
  const Batch<double> o = randomBatch<double>(rows, 3, 2);
  const Batch<double> cot = randomBatch<double>(rows, d, 3);
  Batch<double> grad(rows, d);
  DitDenoiser<double>::Workspace ws;
  model.noiseVjp(a, 17, o, cot, grad, ws);
  const Batch<double> fd = dse::test::noiseVjpByCentralDifferences(model, a, 17, o, cot, 1e-6);
  EXPECT_LT((grad - fd).norm() / fd.norm(), 1e-6);
  EXPECT_LT(maxAbs(grad - fd), 1e-6 * maxAbs(fd));
  EXPECT_GT(maxAbs(fd), 0.1);
}

void expectParameterGradientExact(const DitArchitecture& arch, std::uint64_t seed) {
  DitDenoiser<double> model = perturbedModel<double>(arch, seed);
  const Index rows = 4, d = arch.actionDim();
  const Batch<double> a = randomBatch<double>(rows, d, 1);
  const Batch<double> o = randomBatch<double>(rows, arch.observation_dim, 2);
  const Batch<double> c = randomBatch<double>(rows, d, 3);
  const std::vector<int> t{0, 37, 99, 12};
  DitDenoiser<double>::Workspace ws;
  Batch<double> d_eps;
  const Vector<double> grad = dse::test::parameterGradient(model, a, t, o, c, d_eps, ws);
  const Vector<double> fd = dse::test::parameterGradientByCentralDifferences(model, a, t, o, c, 1e-6);
  EXPECT_LT((grad - fd).norm() / fd.norm(), 1e-6) << arch;
  EXPECT_LT(maxAbs(grad - fd), 1e-6 * maxAbs(fd)) << arch;
  EXPECT_GT(maxAbs(fd), 0.1);
  // Softmax is invariant to a shift of a row's scores, so the key bias b_qkv[C .. 2C) of block 0
  // has no gradient. Offset: x, t and o embedders, then W_qkv.
  const Index w = arch.hidden;
  const Index b_key =
      w * (arch.dof + 1) + w * (arch.time_embedding + 1) + w * (w + 1) + w * arch.observation_dim + 3 * w * w + w;
  EXPECT_LT(maxAbs(grad.segment(b_key, w)), 1e-12 * maxAbs(grad)) << arch;
  EXPECT_GT(maxAbs(grad.segment(b_key - w, w)), 1e-6 * maxAbs(grad)) << arch;  // the query bias has one

  // Accumulates rather than overwrites.
  Vector<double> twice = grad;
  model.trainingBackward(d_eps, twice, ws);
  EXPECT_LT(maxAbs(twice - 2 * grad), 1e-12 * maxAbs(grad));
}

TEST(DitDenoiser, ParameterGradientMatchesCentralDifferences) {
  expectParameterGradientExact(kSmall, 31);
  expectParameterGradientExact(DitArchitecture{3, 2, 0, 8, 1, 4, 2, 4}, 32);  // unconditional, 4 heads of 2
}

TEST(DitDenoiser, TrainingForwardWithOneStepEqualsPredictNoise) {
  const DitDenoiser<double> model = perturbedModel<double>(kSmall, 8);
  const Batch<double> a = randomBatch<double>(10, 15, 1);
  const Batch<double> o = randomBatch<double>(10, 3, 2);
  Batch<double> eps(10, 15), eps_train(10, 15);
  DitDenoiser<double>::Workspace ws;
  model.predictNoise(a, 33, o, eps, ws);
  model.trainingForward(a, std::vector<int>(10, 33), o, eps_train, ws);
  EXPECT_LT(maxAbs(eps - eps_train), 1e-13);
  EXPECT_GT(maxAbs(eps), 0.1);
}

TEST(DitDenoiser, BitIdenticalForAnyThreadCount) {
  const DitDenoiser<float> model = perturbedModel<float>(kDefault, 12, 0.05);
  const Index rows = 50;  // 7 chunks of 8 samples
  const Batch<float> a = randomBatch<float>(rows, kDefault.actionDim(), 1);
  const Batch<float> o = randomBatch<float>(rows, 7, 2);
  Batch<float> eps1(rows, kDefault.actionDim()), eps2 = eps1, vjp1 = eps1, vjp2 = eps1;
  DitDenoiser<float>::Workspace ws;
  bool dispatched = false;
  dse::test::noiseAndVjpOnPool(1, model, a, 9, o, eps1, vjp1, ws);
  dse::test::noiseAndVjpOnPool(2, model, a, 9, o, eps2, vjp2, ws, &dispatched);
  EXPECT_TRUE(dispatched) << "the two-thread pool ran nothing";
  EXPECT_EQ(std::memcmp(eps1.data(), eps2.data(), sizeof(float) * eps1.size()), 0);
  EXPECT_EQ(std::memcmp(vjp1.data(), vjp2.data(), sizeof(float) * vjp1.size()), 0);
  EXPECT_GT(maxAbs(eps1), 0.1f);
  EXPECT_GT(maxAbs(vjp1), 0.1f);
}

TEST(DitDenoiser, WorkspaceIsReusedWithoutReallocation) {
  const DitDenoiser<float> model = perturbedModel<float>(kSmall, 13);
  const Batch<float> a = randomBatch<float>(64, 15, 1);
  const Batch<float> o = randomBatch<float>(64, 3, 2);
  Batch<float> eps(64, 15), grad(64, 15);
  DitDenoiser<float>::Workspace ws;
  model.noiseVjp(a, 1, o, a, grad, ws);
  const auto storage = [&] {
    std::vector<const float*> p{ws.tokens.data(), ws.stream.data(),   ws.modulated.data(), ws.activated.data(),
                                ws.output.data(), ws.d_stream.data(), ws.d_qkv.data(),     ws.d_expanded.data()};
    for (const auto& b : ws.blocks) p.insert(p.end(), {b.qkv.data(), b.probabilities.data(), b.expanded.data()});
    return p;
  };
  const std::vector<const float*> before = storage();
  model.predictNoise(a, 2, o, eps, ws);
  model.noiseVjp(a.topRows(20), 3, o.topRows(20), a.topRows(20), grad.topRows(20), ws);
  model.noiseVjp(a, 4, o, a, grad, ws);
  EXPECT_EQ(storage(), before);
}

TEST(DitDenoiser, InitialisationIsDitsAndSeeded) {
  Rng rng_a(5), rng_b(5), rng_c(6);
  const DitDenoiser<double> a(kDefault, rng_a), b(kDefault, rng_b), c(kDefault, rng_c);
  EXPECT_EQ(a.parameters(), b.parameters());
  EXPECT_NE(a.parameters(), c.parameters());
  // Walk the documented layout: (name, out, in, has bias, kind) with kind 0 zero, 1 Xavier, 2 N(0, 0.02^2).
  struct Layer {
    Index out, in;
    bool bias;
    int kind;
  };
  const Index C = 128, R = 512, D = 7;
  std::vector<Layer> layers{{C, D, true, 1}, {C, 64, true, 2}, {C, C, true, 2}, {C, 7, false, 2}};
  for (int l = 0; l < 4; ++l)
    layers.insert(layers.end(),
                  {{3 * C, C, true, 1}, {C, C, true, 1}, {R, C, true, 1}, {C, R, true, 1}, {6 * C, C, true, 0}});
  layers.insert(layers.end(), {{D, C, true, 0}, {2 * C, C, true, 0}});
  const Vector<double>& p = a.parameters();
  Index at = 0;
  for (const Layer& layer : layers) {
    const auto w = p.segment(at, layer.out * layer.in);
    at += layer.out * layer.in;
    if (layer.bias) {
      EXPECT_EQ(maxAbs(p.segment(at, layer.out)), 0.0) << "bias at " << at;
      at += layer.out;
    }
    const double mean = w.mean(), var = (w.array() - mean).square().mean();
    const auto n = static_cast<double>(w.size());
    // Tolerances of 5 standard errors of the sample mean and variance.
    if (layer.kind == 0) {
      EXPECT_EQ(maxAbs(w), 0.0);
    } else if (layer.kind == 1) {
      const double bound = std::sqrt(6.0 / static_cast<double>(layer.in + layer.out));
      EXPECT_LE(maxAbs(w), bound);
      EXPECT_NEAR(mean, 0.0, 5.0 * bound / std::sqrt(3.0 * n));
      EXPECT_NEAR(var / (bound * bound / 3.0), 1.0, 5.0 * std::sqrt(0.8 / n));  // uniform: Var(s^2) = 0.8 sigma^4 / n
    } else {
      EXPECT_NEAR(mean, 0.0, 5.0 * 0.02 / std::sqrt(n));
      EXPECT_NEAR(std::sqrt(var), 0.02, 5.0 * 0.02 / std::sqrt(2.0 * n));
    }
  }
  EXPECT_EQ(at, p.size());
}

TEST(DitDenoiser, HugeActivationsStayFinite) {
  // Weights of 30 drive LayerNorm inputs, scores and GELU inputs to |z| ~ 1e3 .. 1e5.
  const DitDenoiser<float> model = perturbedModel<float>(kSmall, 14, 30.0);
  const Batch<float> a = randomBatch<float>(8, 15, 1, 100.0);
  const Batch<float> o = randomBatch<float>(8, 3, 2, 100.0);
  Batch<float> eps(8, 15), grad(8, 15);
  DitDenoiser<float>::Workspace ws;
  model.predictNoise(a, 3, o, eps, ws);
  model.noiseVjp(a, 3, o, a, grad, ws);
  EXPECT_TRUE(eps.allFinite());
  EXPECT_TRUE(grad.allFinite());
  EXPECT_GT(maxAbs(ws.blocks[0].expanded.topRows(40)), 1e3f);  // GELU really saw huge inputs
}

TEST(DitDenoiser, RejectsBadArguments) {
  EXPECT_TRUE(dse::testing::trainableModelRejectsBadArguments(perturbedModel<double>(kSmall, 1)));
  DitDenoiser<double> model = perturbedModel<double>(kSmall, 1);
  DitDenoiser<double>::Workspace ws;
  const Batch<double> a = randomBatch<double>(4, 15, 1), o = randomBatch<double>(4, 3, 2);
  Batch<double> eps(4, 15), small(3, 15);
  EXPECT_THROW(model.noiseVjp(a, 0, o, small, eps, ws), dse::DimensionMismatch);
  // An empty batch is a no-op.
  Batch<double> none(0, 15);
  EXPECT_NO_THROW(model.predictNoise(none, 0, Batch<double>(0, 3), none, ws));
}

}  // namespace
