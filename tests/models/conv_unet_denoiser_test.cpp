#include "dse/models/conv_unet_denoiser.hpp"

#include <gtest/gtest.h>

#include <unistd.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <limits>
#include <numbers>
#include <sstream>
#include <string>
#include <vector>

#include "dse/io/crc32.hpp"
#include "dse/io/little_endian.hpp"
#include "dse/models/layers/conv1d.hpp"
#include "dse/models/layers/group_norm.hpp"
#include "dse/models/layers/mish.hpp"
#include "dse/models/mlp_denoiser.hpp"
#include "dse/persistence/policy_file.hpp"
#include "dse/testing/score_model_properties.hpp"
#include "dse/testing/trainable_model_properties.hpp"
#include "dse/thread_pool.hpp"
#include "dse/training/ddpm_loss.hpp"
#include "dse/training/ddpm_trainer.hpp"
#include "models/gradient_check.hpp"
#include "models/naive_reference.hpp"
#include "pool_runs.hpp"

namespace {

using dse::Batch;
using dse::BetaSchedule;
using dse::ConvUnetArchitecture;
using dse::ConvUnetDenoiser;
using dse::DiffusionPolicy;
using dse::Index;
using dse::Normalizer;
using dse::Rng;
using dse::Vector;
using dse::test::maxAbs;
using dse::test::randomBatch;

static_assert(dse::ScoreModel<ConvUnetDenoiser<float>>);
static_assert(dse::DifferentiableScoreModel<ConvUnetDenoiser<double>>);
static_assert(dse::TrainableModel<ConvUnetDenoiser<double>>);
static_assert(dse::PersistentModel<ConvUnetDenoiser<float>>);
static_assert(dse::PersistentModel<ConvUnetDenoiser<double>>);
static_assert(dse::DeclaresHorizon<ConvUnetDenoiser<float>>);

// horizon 8 x dof 2, observation 2, 4 channels, 2 levels, kernel 3, 2 groups, embedding 4.
const ConvUnetArchitecture kSmall{8, 2, 2, 4, 2, 3, 2, 4};
// Three levels (two up stages, one concatenating an upsampled signal), kernel 5 longer than the
// deepest level's 2 positions, one channel per group, unconditional.
const ConvUnetArchitecture kDeep{8, 3, 0, 4, 3, 5, 4, 6};
// One level: no Down, no Up, an odd horizon.
const ConvUnetArchitecture kFlat{5, 2, 1, 6, 1, 3, 3, 4};
// The benchmark's shape: horizon 32 x dof 7, observation 7, the default sizes.
const ConvUnetArchitecture kDefault{32, 7, 7};

// PyTorch's initialisation plus N(0, scale^2) on every parameter, so that GroupNorm's gamma and beta
// are not exactly 1 and 0 for the checks.
template <class Scalar>
ConvUnetDenoiser<Scalar> perturbedModel(const ConvUnetArchitecture& arch, std::uint64_t seed, double scale = 0.1) {
  Rng rng(seed);
  ConvUnetDenoiser<Scalar> model(arch, rng);
  Vector<Scalar> p = model.parameters();
  for (Index i = 0; i < p.size(); ++i) p[i] += static_cast<Scalar>(scale * rng.normal());
  model.setParameters(p);
  return model;
}

// ---------------------------------------------------------------------------------------------
// An independent evaluation of the documented definition for one sample: plain loops over
// std::vector, parameters read by walking the documented layout, Mish as z tanh(log1p(exp(z))),
// Up as the transposed convolution itself (not its two phases). Records the layout's segments.
class NaiveUnet {
 public:
  using Vec = std::vector<double>;
  using Signal = std::vector<Vec>;  // positions x channels
  enum class Kind { kUniform, kGamma, kBeta };
  struct Segment {
    Index offset, size, fan_in;
    Kind kind;
  };

  NaiveUnet(const ConvUnetArchitecture& arch, const Vector<double>& theta) : a_(arch), theta_(theta) {}

  Vec operator()(const double* action, double t, const double* obs) {
    at_ = 0;
    segments.clear();
    const Index e = a_.time_embedding, k = a_.kernel_size, levels = a_.levels;
    const double* w1 = take(4 * e * e, e);
    const double* b1 = take(4 * e, e);
    const double* w2 = take(e * 4 * e, 4 * e);
    const double* b2 = take(e, 4 * e);
    Vec hidden = affine(w1, b1, sinusoid(t, e), 4 * e);
    for (double& v : hidden) v = mish(v);
    Vec m = affine(w2, b2, hidden, e);
    for (Index j = 0; j < a_.observation_dim; ++j) m.push_back(obs[j]);
    for (double& v : m) v = mish(v);
    Signal x(static_cast<std::size_t>(a_.horizon));
    for (Index p = 0; p < a_.horizon; ++p) x[p] = Vec(action + p * a_.dof, action + (p + 1) * a_.dof);
    std::vector<Signal> skips;
    for (Index l = 0; l < levels; ++l) {
      const Index c = a_.channels << l;
      x = block(x, c, m);
      x = block(x, c, m);
      skips.push_back(x);
      if (l + 1 < levels) {
        const double* w = take(c * 3 * c, 3 * c);
        const double* b = take(c, 3 * c);
        x = conv(x, w, b, c, 3, 2, 1);
      }
    }
    const Index deepest = a_.channels << (levels - 1);
    x = block(x, deepest, m);
    x = block(x, deepest, m);
    for (Index l = levels - 1; l >= 1; --l) {
      for (std::size_t p = 0; p < x.size(); ++p) x[p].insert(x[p].end(), skips[l][p].begin(), skips[l][p].end());
      const Index c = a_.channels << (l - 1);
      x = block(x, c, m);
      x = block(x, c, m);
      const double* u = take(4 * c * c, 4 * c);
      const double* b = take(c, 4 * c);
      x = transposedConv(x, u, b, c);
    }
    const Index c0 = a_.channels;
    const double* w = take(c0 * k * c0, k * c0);
    const double* b = take(c0, k * c0);
    const double* gamma0 = gamma(c0);
    const double* beta0 = beta(c0);
    x = groupNorm(conv(x, w, b, c0, k, 1, k / 2), gamma0, beta0);
    for (Vec& row : x)
      for (double& v : row) v = mish(v);
    const double* w_out = take(a_.dof * c0, c0);
    const double* b_out = take(a_.dof, c0);
    EXPECT_EQ(at_, theta_.size());  // the layout was walked to its end
    Vec out;
    for (const Vec& row : x) {
      const Vec y = affine(w_out, b_out, row, a_.dof);
      out.insert(out.end(), y.begin(), y.end());
    }
    return out;
  }

  std::vector<Segment> segments;  // of the last evaluation, in parameter order

 private:
  const double* take(Index n, Index fan_in, Kind kind = Kind::kUniform) {
    segments.push_back({at_, n, fan_in, kind});
    const double* p = theta_.data() + at_;
    at_ += n;
    return p;
  }
  static double mish(double z) { return z * std::tanh(std::log1p(std::exp(z))); }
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
    const auto in = static_cast<Index>(x.size());
    for (Index i = 0; i < out; ++i) {
      double z = b[i];
      for (Index j = 0; j < in; ++j) z += w[i * in + j] * x[j];
      y[i] = z;
    }
    return y;
  }
  // Conv1d with W (out, k, in) row-major, zero padding.
  static Signal conv(const Signal& x, const double* w, const double* b, Index out, Index k, Index stride, Index pad) {
    const auto length = static_cast<Index>(x.size()), in = static_cast<Index>(x[0].size());
    const Index out_length = (length + 2 * pad - k) / stride + 1;
    Signal y(static_cast<std::size_t>(out_length), Vec(static_cast<std::size_t>(out)));
    for (Index p = 0; p < out_length; ++p)
      for (Index o = 0; o < out; ++o) {
        double z = b[o];
        for (Index j = 0; j < k; ++j) {
          const Index q = p * stride - pad + j;
          if (q < 0 || q >= length) continue;
          for (Index c = 0; c < in; ++c) z += w[o * k * in + j * in + c] * x[q][c];
        }
        y[p][o] = z;
      }
    return y;
  }
  // ConvTranspose1d(c, c, 4, stride 2, padding 1): y[q] = b + sum over i, j with q = 2i - 1 + j of
  // w[:, :, j]^T x[i], its weight w (in, out, 4) read back from [U_e; U_o] as documented.
  static Signal transposedConv(const Signal& x, const double* u, const double* b, Index c) {
    const auto length = static_cast<Index>(x.size());
    const auto w = [&](Index i, Index o, Index j) {
      switch (j) {
        case 3:
          return u[o * 2 * c + i];
        case 1:
          return u[o * 2 * c + c + i];
        case 2:
          return u[(c + o) * 2 * c + i];
        default:
          return u[(c + o) * 2 * c + c + i];
      }
    };
    Signal y(static_cast<std::size_t>(2 * length), Vec(static_cast<std::size_t>(c)));
    for (Index q = 0; q < 2 * length; ++q)
      for (Index o = 0; o < c; ++o) {
        double z = b[o];
        for (Index i = 0; i < length; ++i)
          for (Index j = 0; j < 4; ++j)
            if (q == 2 * i - 1 + j)
              for (Index ci = 0; ci < c; ++ci) z += w(ci, o, j) * x[i][ci];
        y[q][o] = z;
      }
    return y;
  }
  Signal groupNorm(const Signal& x, const double* gamma, const double* beta) const {
    const auto length = static_cast<Index>(x.size()), c = static_cast<Index>(x[0].size());
    const Index width = c / a_.groups;
    Signal y = x;
    for (Index g = 0; g < a_.groups; ++g) {
      double mean = 0.0, var = 0.0;
      for (Index p = 0; p < length; ++p)
        for (Index j = g * width; j < (g + 1) * width; ++j) mean += x[p][j];
      mean /= static_cast<double>(length * width);
      for (Index p = 0; p < length; ++p)
        for (Index j = g * width; j < (g + 1) * width; ++j) var += (x[p][j] - mean) * (x[p][j] - mean);
      var /= static_cast<double>(length * width);
      for (Index p = 0; p < length; ++p)
        for (Index j = g * width; j < (g + 1) * width; ++j)
          y[p][j] = gamma[j] * (x[p][j] - mean) / std::sqrt(var + 1e-5) + beta[j];
    }
    return y;
  }
  const double* gamma(Index c) { return take(c, 0, Kind::kGamma); }
  const double* beta(Index c) { return take(c, 0, Kind::kBeta); }
  Signal block(const Signal& x, Index out, const Vec& m) {
    const auto in = static_cast<Index>(x[0].size());
    const Index k = a_.kernel_size, g = static_cast<Index>(m.size());
    // The block's parameters in layout order: conv1, norm1, conv2, norm2, FiLM, residual.
    const double* w1 = take(out * k * in, k * in);
    const double* b1 = take(out, k * in);
    const double* gamma1 = gamma(out);
    const double* beta1 = beta(out);
    const double* w2 = take(out * k * out, k * out);
    const double* b2 = take(out, k * out);
    const double* gamma2 = gamma(out);
    const double* beta2 = beta(out);
    const double* wf = take(2 * out * g, g);
    const double* bf = take(2 * out, g);
    const double* wr = in != out ? take(out * in, in) : nullptr;
    const double* br = in != out ? take(out, in) : nullptr;
    const Vec film = affine(wf, bf, m, 2 * out);
    Signal h = groupNorm(conv(x, w1, b1, out, k, 1, k / 2), gamma1, beta1);
    for (Vec& row : h)
      for (Index j = 0; j < out; ++j) row[j] = film[j] * mish(row[j]) + film[out + j];
    Signal y = groupNorm(conv(h, w2, b2, out, k, 1, k / 2), gamma2, beta2);
    for (std::size_t p = 0; p < y.size(); ++p) {
      const Vec r = wr ? affine(wr, br, x[p], out) : x[p];
      for (Index j = 0; j < out; ++j) y[p][j] = mish(y[p][j]) + r[j];
    }
    return y;
  }

  ConvUnetArchitecture a_;
  const Vector<double>& theta_;
  Index at_ = 0;
};

std::string describe(const ConvUnetArchitecture& arch) {
  std::ostringstream out;
  out << arch;
  return out.str();
}

// ---------------------------------------------------------------------------------------------

TEST(ConvUnetArchitecture, ParameterCountOfTheDefault) {
  // time 256 x 65 + 64 x 257; G = 64 + 7 = 71. A block (cin -> cout) has conv1 cout (5 cin + 1),
  // norm 2 cout, conv2 cout (5 cout + 1), norm 2 cout, FiLM 2 cout x 72, residual cout (cin + 1).
  const auto block = [](Index cin, Index cout) {
    return cout * (5 * cin + 1) + 2 * cout + cout * (5 * cout + 1) + 2 * cout + 2 * cout * 72 +
           (cin != cout ? cout * (cin + 1) : 0);
  };
  EXPECT_EQ(block(7, 64), 32832);
  EXPECT_EQ(block(128, 128), 183040);
  const Index expected = 256 * 65 + 64 * 257                               // time MLP
                         + block(7, 64) + block(64, 64) + 64 * 193         // level 0 and Down
                         + block(64, 128) + block(128, 128)                // level 1
                         + 2 * block(128, 128)                             // mid
                         + block(256, 64) + block(64, 64) + 64 * 256 + 64  // up stage and Up
                         + 64 * 321 + 128 + 7 * 65;                        // final conv, norm, output
  EXPECT_EQ(expected, 1044935);
  EXPECT_EQ(kDefault.numParameters(), expected);
  EXPECT_EQ(ConvUnetDenoiser<float>(kDefault).numParameters(), expected);
  EXPECT_EQ(kDefault.actionDim(), 224);
  EXPECT_EQ(kDefault.conditionDim(), 71);
}

TEST(ConvUnetArchitecture, RejectsInvalidHyperParametersNamingTheField) {
  const auto errorOf = [](auto change) {
    ConvUnetArchitecture a = kDefault;
    change(a);
    try {
      a.validate();
    } catch (const dse::InvalidArgument& e) {
      return std::string(e.what());
    }
    return std::string("(no InvalidArgument)");
  };
  const auto expectError = [&](auto change, const std::string& text) {
    const std::string error = errorOf(change);
    EXPECT_NE(error.find(text), std::string::npos) << error;
  };
  expectError(
      [](auto& a) {
        a.levels = 3;
        a.horizon = 30;
      },
      "horizon = 30 is not divisible by 2^(levels - 1) = 4");
  expectError([](auto& a) { a.levels = 7; }, "horizon = 32 is not divisible by 2^(levels - 1) = 64");
  EXPECT_NO_THROW((ConvUnetArchitecture{32, 7, 7, 64, 6}.validate()));  // the deepest level has 1 position
  expectError([](auto& a) { a.kernel_size = 4; }, "kernel_size = 4 is not odd");
  expectError([](auto& a) { a.kernel_size = 0; }, "kernel_size = 0 is outside [1, 255]");
  expectError([](auto& a) { a.groups = 3; }, "groups = 3 does not divide channels = 64");
  expectError([](auto& a) { a.groups = 65; }, "groups = 65 is outside [1, 64]");
  expectError([](auto& a) { a.levels = 0; }, "levels = 0 is outside [1, 16]");
  expectError([](auto& a) { a.horizon = 0; }, "horizon = 0 is outside");
  expectError([](auto& a) { a.dof = 0; }, "dof = 0 is outside");
  expectError([](auto& a) { a.observation_dim = -1; }, "observation_dim = -1 is outside");
  expectError([](auto& a) { a.channels = 0; }, "channels = 0 is outside");
  expectError([](auto& a) { a.time_embedding = 9; }, "time_embedding = 9 is not even");
  expectError(
      [](auto& a) {
        a.channels = 1 << 19;
        a.horizon = 4;
        a.levels = 3;
        a.groups = 1;
      },
      "channels = 524288");
  EXPECT_EQ(errorOf([](auto&) {}), "(no InvalidArgument)");
  EXPECT_NO_THROW((ConvUnetArchitecture{5, 1, 0, 1, 1, 1, 1, 2}.validate()));  // the smallest sizes
  ConvUnetArchitecture bad = kDefault;
  bad.groups = 7;
  EXPECT_THROW(static_cast<void>(bad.numParameters()), dse::InvalidArgument);
  EXPECT_THROW(ConvUnetDenoiser<double>{bad}, dse::InvalidArgument);

  const std::vector<std::int64_t> values = kSmall.hyperParameters();
  EXPECT_EQ(values, (std::vector<std::int64_t>{8, 2, 2, 4, 2, 3, 2, 4}));
  EXPECT_EQ(ConvUnetArchitecture::fromHyperParameters(values), kSmall);
  EXPECT_THROW(ConvUnetArchitecture::fromHyperParameters(std::span(values).first(7)), dse::InvalidArgument);
  std::vector<std::int64_t> odd_kernel = values;
  odd_kernel[5] = 2;
  EXPECT_THROW(ConvUnetArchitecture::fromHyperParameters(odd_kernel), dse::InvalidArgument);
  std::ostringstream text;
  text << kSmall;
  EXPECT_EQ(text.str(),
            "conv_unet1d(horizon 8, dof 2, observation_dim 2, channels 4, levels 2, kernel_size 3, "
            "groups 2, time_embedding 4)");
}

// A hand-computed convolution: 2 samples of 4 positions x 2 channels, x_1 = -x_0, one output
// channel with taps [1 0], [0 1], [-1 2] and bias 0.5, 'same' padding:
//   y[p] = 0.5 + x[p-1][0] + x[p][1] - x[p+1][0] + 2 x[p+1][1].
TEST(Conv1d, MatchesAHandComputedExample) {
  Batch<double> x(8, 2);
  x << 1, 2, 3, 4, 5, 6, 7, 8, -1, -2, -3, -4, -5, -6, -7, -8;
  Batch<double> w(1, 6);
  w << 1, 0, 0, 1, -1, 2;
  Eigen::RowVectorXd b(1);
  b << 0.5;
  Batch<double> cols(8, 6), y(8, 1);
  dse::conv1d<double>(x, 2, 4, dse::Conv1dGeometry::same(3), w, b, cols, y);
  Batch<double> expected(8, 1);
  expected << 7.5, 12.5, 18.5, 13.5, -6.5, -11.5, -17.5, -12.5;
  EXPECT_EQ(y, expected);
  // The im2col row of sample 1, position 0: zeros, then x_1[0], x_1[1].
  EXPECT_EQ(cols.row(4), (Eigen::RowVectorXd(6) << 0, 0, -1, -2, -3, -4).finished());

  // Stride 2, padding 1: positions 0 and 2 of the 'same' result.
  const dse::Conv1dGeometry down{3, 2, 1};
  EXPECT_EQ(down.outputLength(4), 2);
  Batch<double> cols2(4, 6), y2(4, 1);
  dse::conv1d<double>(x, 2, 4, down, w, b, cols2, y2);
  EXPECT_EQ(y2, (Batch<double>(4, 1) << 7.5, 18.5, -6.5, -17.5).finished());

  // Reverse mode for dy = 1 at sample 0, position 0: dx gets tap 1 at position 0 and tap 2 at
  // position 1 (tap 0 falls on the padding); dW is that im2col row, db 1.
  Batch<double> dy = Batch<double>::Zero(8, 1), dx = Batch<double>::Zero(8, 2), d_cols(8, 6);
  dy(0, 0) = 1.0;
  dse::conv1dInputGradient<double>(dy, 2, 4, dse::Conv1dGeometry::same(3), w, d_cols, dx);
  Batch<double> expected_dx = Batch<double>::Zero(8, 2);
  expected_dx.row(0) << 0, 1;
  expected_dx.row(1) << -1, 2;
  EXPECT_EQ(dx, expected_dx);
  Batch<double> dw = Batch<double>::Zero(1, 6);
  Eigen::RowVectorXd db = Eigen::RowVectorXd::Zero(1);
  dse::conv1dParameterGradient<double>(x, 2, 4, dse::Conv1dGeometry::same(3), dy, cols, dw, db);
  EXPECT_EQ(dw, (Batch<double>(1, 6) << 0, 0, 1, 2, 3, 4).finished());
  EXPECT_EQ(db[0], 1.0);

  // The adjoint identity <dy, conv(x) - b> = <im2col^T(dy W), x> on random data, stride 2.
  const Batch<double> xr = randomBatch<double>(10, 3, 1), wr = randomBatch<double>(4, 9, 2);
  const Batch<double> dyr = randomBatch<double>(6, 4, 3);
  Batch<double> yr(6, 4), colsr(6, 9), dxr = Batch<double>::Zero(10, 3);
  dse::conv1d<double>(xr, 2, 5, down, wr, Eigen::RowVectorXd::Zero(4), colsr, yr);
  dse::conv1dInputGradient<double>(dyr, 2, 5, down, wr, colsr, dxr);
  EXPECT_NEAR(dyr.cwiseProduct(yr).sum(), dxr.cwiseProduct(xr).sum(), 1e-12);

  EXPECT_THROW(dse::conv1d<double>(x, 3, 4, dse::Conv1dGeometry::same(3), w, b, cols, y), dse::DimensionMismatch);
  EXPECT_THROW(static_cast<void>(dse::Conv1dGeometry{5, 1, 0}.outputLength(4)), dse::DimensionMismatch);
}

TEST(Mish, MatchesItsDefinitionAndSlope) {
  Batch<double> z(1, 41), out(1, 41), slope = Batch<double>::Ones(1, 41);
  for (Index j = 0; j < 41; ++j) z(0, j) = -30.0 + 1.5 * static_cast<double>(j);
  dse::mish<double>(z, out);
  dse::mishBackward<double>(z, slope);
  for (Index j = 0; j < 41; ++j) {
    const double v = z(0, j);
    const auto f = [](double s) { return s * std::tanh(std::log1p(std::exp(s))); };
    EXPECT_NEAR(out(0, j), f(v), 1e-15 * std::max(1.0, std::abs(v))) << v;
    EXPECT_NEAR(slope(0, j), (f(v + 1e-6) - f(v - 1e-6)) / 2e-6, 1e-8) << v;
  }
  // Float: huge inputs give themselves (r is exactly 1), huge negative ones the value at -80,
  // a tiny normal number; nothing is subnormal, infinite or NaN.
  Batch<float> zf(1, 6), of(1, 6), df = Batch<float>::Ones(1, 6);
  zf << 1e4f, 25.0f, -1e4f, -85.0f, -45.0f, -80.0f;
  dse::mish<float>(zf, of);
  dse::mishBackward<float>(zf, df);
  EXPECT_EQ(of(0, 0), 1e4f);
  EXPECT_EQ(of(0, 1), 25.0f);
  EXPECT_EQ(df(0, 0), 1.0f);
  EXPECT_EQ(of(0, 2), of(0, 5));
  EXPECT_NEAR(of(0, 5), -80.0 * std::exp(-80.0), 1e-38);
  for (Index j = 0; j < 6; ++j) {
    EXPECT_TRUE(std::isnormal(of(0, j))) << zf(0, j) << " -> " << of(0, j);
    EXPECT_TRUE(std::isfinite(df(0, j)) && (df(0, j) == 0.0f || std::isnormal(df(0, j)))) << df(0, j);
  }
}

// y and dL/dx = the reverse mode of sum c * y against the definition, block by block.
void expectGroupNormMatchesItsDefinition(Index samples, Index length, Index channels, Index groups) {
  const Index rows = samples * length, width = channels / groups;
  const Batch<double> x = randomBatch<double>(rows, channels, 1, 2.0);
  const Batch<double> gamma = randomBatch<double>(1, channels, 2), beta = randomBatch<double>(1, channels, 3);
  const Batch<double> c = randomBatch<double>(rows, channels, 4);
  Batch<double> xhat(rows, channels), y(rows, channels), rstd(samples, groups), d = c;
  dse::groupNorm<double>(x, length, groups, gamma, beta, xhat, y, rstd);
  dse::groupNormBackward<double>(xhat, rstd, length, groups, gamma, d);
  double worst_y = 0.0, worst_d = 0.0;
  for (Index b = 0; b < samples; ++b)
    for (Index g = 0; g < groups; ++g) {
      const auto block = x.block(b * length, g * width, length, width);
      const double n = static_cast<double>(length * width), mean = block.mean();
      const double r = 1.0 / std::sqrt((block.array() - mean).square().mean() + 1e-5);
      EXPECT_NEAR(rstd(b, g), r, 1e-13 * r);
      const Eigen::ArrayXXd xh = (block.array() - mean) * r;
      const Eigen::ArrayXXd dxh = c.block(b * length, g * width, length, width).array().rowwise() *
                                  gamma.row(0).segment(g * width, width).array();
      const Eigen::ArrayXXd dx = r * (dxh - dxh.sum() / n - xh * (dxh * xh).sum() / n);
      const Eigen::ArrayXXd ys = (xh.rowwise() * gamma.row(0).segment(g * width, width).array()).rowwise() +
                                 beta.row(0).segment(g * width, width).array();
      worst_y = std::max(worst_y, (y.block(b * length, g * width, length, width).array() - ys).abs().maxCoeff());
      worst_d = std::max(worst_d, (d.block(b * length, g * width, length, width).array() - dx).abs().maxCoeff());
    }
  EXPECT_LT(worst_y, 1e-12) << channels << " channels in " << groups << " groups";
  EXPECT_LT(worst_d, 1e-12) << channels << " channels in " << groups << " groups";
}

TEST(GroupNorm, MatchesItsDefinitionForNarrowAndWideGroups) {
  expectGroupNormMatchesItsDefinition(3, 5, 64, 8);    // spans of whole 8-channel groups
  expectGroupNormMatchesItsDefinition(2, 4, 640, 64);  // 10-channel groups, spans of 250 channels
  expectGroupNormMatchesItsDefinition(2, 3, 600, 2);   // groups of 300 channels, wider than a span
  expectGroupNormMatchesItsDefinition(2, 3, 5, 5);     // one channel per group
}

TEST(GroupNorm, MatchesItsDefinitionAndReverseMode) {
  // 2 samples of 3 positions, 4 channels in 2 groups.
  const Batch<double> x = randomBatch<double>(6, 4, 1, 2.0);
  Eigen::RowVectorXd gamma(4), beta(4);
  gamma << 1.5, -0.5, 2.0, 0.25;
  beta << 0.1, 0.2, -0.3, 0.4;
  Batch<double> xhat(6, 4), y(6, 4), rstd(2, 2);
  dse::groupNorm<double>(x, 3, 2, gamma, beta, xhat, y, rstd);
  for (Index b = 0; b < 2; ++b)
    for (Index g = 0; g < 2; ++g) {
      const auto block = x.block(3 * b, 2 * g, 3, 2);
      const double mean = block.mean(), var = (block.array() - mean).square().mean();
      EXPECT_NEAR(rstd(b, g), 1.0 / std::sqrt(var + 1e-5), 1e-13);
      for (Index p = 0; p < 3; ++p)
        for (Index j = 0; j < 2; ++j)
          EXPECT_NEAR(y(3 * b + p, 2 * g + j),
                      gamma[2 * g + j] * (block(p, j) - mean) / std::sqrt(var + 1e-5) + beta[2 * g + j], 1e-13);
    }
  // L = sum c * y: dL/dx by the reverse mode against central differences.
  const Batch<double> c = randomBatch<double>(6, 4, 2);
  Batch<double> d = c;
  Eigen::RowVectorXd d_gamma = Eigen::RowVectorXd::Zero(4), d_beta = Eigen::RowVectorXd::Zero(4);
  dse::groupNormAffineGradient<double>(xhat, d, d_gamma, d_beta);
  dse::groupNormBackward<double>(xhat, rstd, 3, 2, gamma, d);
  const auto loss = [&](const Batch<double>& xs, const Eigen::RowVectorXd& gs, const Eigen::RowVectorXd& bs) {
    Batch<double> xh(6, 4), ys(6, 4), r(2, 2);
    dse::groupNorm<double>(xs, 3, 2, gs, bs, xh, ys, r);
    return c.cwiseProduct(ys).sum();
  };
  const double h = 1e-6;
  for (Index i = 0; i < 6; ++i)
    for (Index j = 0; j < 4; ++j) {
      Batch<double> up = x, down = x;
      up(i, j) += h;
      down(i, j) -= h;
      EXPECT_NEAR(d(i, j), (loss(up, gamma, beta) - loss(down, gamma, beta)) / (2 * h), 1e-8);
    }
  for (Index j = 0; j < 4; ++j) {
    Eigen::RowVectorXd up = gamma, down = gamma;
    up[j] += h;
    down[j] -= h;
    EXPECT_NEAR(d_gamma[j], (loss(x, up, beta) - loss(x, down, beta)) / (2 * h), 1e-8);
    EXPECT_NEAR(d_beta[j], c.col(j).sum(), 1e-13);
  }
}

TEST(ConvUnetDenoiser, PredictNoiseEqualsTheNaiveReferenceInDouble) {
  for (const ConvUnetArchitecture& arch : {kSmall, kDeep, kFlat}) {
    const ConvUnetDenoiser<double> model = perturbedModel<double>(arch, 7);
    const Index rows = 70;  // 32 samples per chunk at horizon 8: three chunks
    const Batch<double> a = randomBatch<double>(rows, arch.actionDim(), 1);
    const Batch<double> o = randomBatch<double>(rows, arch.observation_dim, 2);
    Batch<double> eps(rows, arch.actionDim());
    ConvUnetDenoiser<double>::Workspace ws;
    NaiveUnet naive(arch, model.parameters());
    for (const int t : {0, 13, 99}) {
      const double worst = dse::test::worstAgainstNaive(model, naive, a, t, o, eps, ws, 3);
      EXPECT_LT(worst, 1e-12) << arch << " t = " << t;
      EXPECT_GT(maxAbs(eps), 0.1);  // the comparison is not between zeros
    }
  }
}

TEST(ConvUnetDenoiser, UnconditionalModelAcceptsAnEmptyObservation) {
  const ConvUnetDenoiser<double> model = perturbedModel<double>(kDeep, 3);
  const Batch<double> a = randomBatch<double>(4, kDeep.actionDim(), 5);
  Batch<double> eps(4, kDeep.actionDim()), eps_rows = eps;
  ConvUnetDenoiser<double>::Workspace ws;
  model.predictNoise(a, 5, Batch<double>(0, 0), eps, ws);
  model.predictNoise(a, 5, Batch<double>(4, 0), eps_rows, ws);
  EXPECT_EQ(eps, eps_rows);
}

TEST(ConvUnetDenoiser, FloatAgreesWithDouble) {
  Rng rng(11);
  const ConvUnetDenoiser<double> model(kDefault, rng);
  const ConvUnetDenoiser<float> model_f = model.cast<float>();
  const Batch<double> a = randomBatch<double>(20, kDefault.actionDim(), 1);
  const Batch<double> o = randomBatch<double>(20, 7, 2);
  Batch<double> eps(20, kDefault.actionDim());
  Batch<float> eps_f(20, kDefault.actionDim());
  ConvUnetDenoiser<double>::Workspace ws;
  ConvUnetDenoiser<float>::Workspace ws_f;
  model.predictNoise(a, 42, o, eps, ws);
  model_f.predictNoise(a.cast<float>(), 42, o.cast<float>(), eps_f, ws_f);
  const double diff = maxAbs(eps_f.cast<double>() - eps);
  EXPECT_LT(diff, 1e-4 * std::max(1.0, maxAbs(eps))) << diff;
  EXPECT_GT(diff, 0.0);  // float really ran in float
  EXPECT_GT(maxAbs(eps), 0.1);
}

TEST(ConvUnetDenoiser, ScoreModelPropertiesHold) {
  const ConvUnetDenoiser<double> model = perturbedModel<double>(kSmall, 5);
  dse::testing::ScoreModelCheckOptions options;
  options.batch = 7;
  options.steps = {0, 50, 99};
  EXPECT_TRUE(dse::testing::scoreModelPropertiesHold(model, options));
  const ConvUnetDenoiser<float> model_f = model.cast<float>();
  options.check_vjp = false;  // central differences need double
  EXPECT_TRUE(dse::testing::scoreModelPropertiesHold(model_f, options));
}

TEST(ConvUnetDenoiser, NoiseVjpMatchesCentralDifferences) {
  for (const ConvUnetArchitecture& arch : {kSmall, kDeep, kFlat}) {
    const ConvUnetDenoiser<double> model = perturbedModel<double>(arch, 21);
    const Index rows = 40, d = arch.actionDim();  // two chunks at horizon 8
    const Batch<double> a = randomBatch<double>(rows, d, 1);
    const Batch<double> o = randomBatch<double>(rows, arch.observation_dim, 2);
    const Batch<double> cot = randomBatch<double>(rows, d, 3);
    Batch<double> grad(rows, d);
    ConvUnetDenoiser<double>::Workspace ws;
    model.noiseVjp(a, 17, o, cot, grad, ws);
    const Batch<double> fd = dse::test::noiseVjpByCentralDifferences(model, a, 17, o, cot, 1e-6);
    const double relative = (grad - fd).norm() / fd.norm();
    std::printf("noiseVjp vs central differences, %s: relative error %.2e, max abs error %.2e (max |fd| %.2f)\n",
                describe(arch).c_str(), relative, maxAbs(grad - fd), maxAbs(fd));
    EXPECT_LT(relative, 1e-6) << arch;
    EXPECT_LT(maxAbs(grad - fd), 1e-6 * maxAbs(fd)) << arch;
    EXPECT_GT(maxAbs(fd), 0.1);
  }
}

// `dead`: parameters that cannot move the loss, which must get a zero gradient (up to rounding).
void expectParameterGradientExact(const ConvUnetArchitecture& arch, std::uint64_t seed, Index dead) {
  ConvUnetDenoiser<double> model = perturbedModel<double>(arch, seed);
  const Index rows = 3, d = arch.actionDim();
  const Batch<double> a = randomBatch<double>(rows, d, 1);
  const Batch<double> o = randomBatch<double>(rows, arch.observation_dim, 2);
  const Batch<double> c = randomBatch<double>(rows, d, 3);
  const std::vector<int> t{0, 37, 99};
  ConvUnetDenoiser<double>::Workspace ws;
  Batch<double> d_eps;
  const Vector<double> grad = dse::test::parameterGradient(model, a, t, o, c, d_eps, ws);
  const Vector<double> fd = dse::test::parameterGradientByCentralDifferences(model, a, t, o, c, 1e-6);
  const double relative = (grad - fd).norm() / fd.norm();
  std::printf(
      "parameter gradient vs central differences, %s, %lld parameters: relative error %.2e, "
      "max abs error %.2e (max |fd| %.2f)\n",
      describe(arch).c_str(), static_cast<long long>(model.numParameters()), relative, maxAbs(grad - fd), maxAbs(fd));
  EXPECT_LT(relative, 1e-6) << arch;
  EXPECT_LT(maxAbs(grad - fd), 1e-6 * maxAbs(fd)) << arch;
  EXPECT_GT(maxAbs(fd), 0.1);
  EXPECT_EQ((grad.array().abs() <= 1e-12 * maxAbs(grad)).count(), dead) << arch;

  // Accumulates rather than overwrites.
  Vector<double> twice = grad;
  model.trainingBackward(d_eps, twice, ws);
  EXPECT_LT(maxAbs(twice - 2 * grad), 1e-12 * maxAbs(grad));
}

TEST(ConvUnetDenoiser, ParameterGradientMatchesCentralDifferences) {
  expectParameterGradientExact(kSmall, 31, 0);
  // kDeep's kernel 5 over the 2 positions of its deepest level: taps 0 and 4 of every convolution
  // there only ever see padding. Level-2 blocks 8 -> 16 and 16 -> 16, the two mid blocks, the up
  // blocks 32 -> 8 and 8 -> 8: 2 taps x (16 (8 + 16) + 16 (16 + 16) + 2 x 16 (16 + 16) + 8 (32 + 8) + 8 (8 + 8)).
  // And with one channel per group at 4 channels, GroupNorm removes the bias of every convolution
  // before it: both of the four 4-channel blocks' and the final convolution's, 9 x 4.
  expectParameterGradientExact(kDeep, 32, 2 * (16 * 24 + 16 * 32 + 2 * 16 * 32 + 8 * 40 + 8 * 16) + 9 * 4);
  expectParameterGradientExact(kFlat, 33, 0);
}

TEST(ConvUnetDenoiser, TrainingForwardWithOneStepEqualsPredictNoise) {
  const ConvUnetDenoiser<double> model = perturbedModel<double>(kSmall, 8);
  const Batch<double> a = randomBatch<double>(40, 16, 1);
  const Batch<double> o = randomBatch<double>(40, 2, 2);
  Batch<double> eps(40, 16), eps_train(40, 16);
  ConvUnetDenoiser<double>::Workspace ws;
  model.predictNoise(a, 33, o, eps, ws);
  model.trainingForward(a, std::vector<int>(40, 33), o, eps_train, ws);
  EXPECT_LT(maxAbs(eps - eps_train), 1e-13);
  EXPECT_GT(maxAbs(eps), 0.1);
}

TEST(ConvUnetDenoiser, BitIdenticalForAnyThreadCount) {
  Rng rng(12);
  const ConvUnetDenoiser<float> model(kDefault, rng);
  const Index rows = 50;  // 7 chunks of 8 samples
  const Batch<float> a = randomBatch<float>(rows, kDefault.actionDim(), 1);
  const Batch<float> o = randomBatch<float>(rows, 7, 2);
  Batch<float> eps1(rows, kDefault.actionDim()), eps2 = eps1, vjp1 = eps1, vjp2 = eps1;
  ConvUnetDenoiser<float>::Workspace ws;
  bool dispatched = false;
  dse::test::noiseAndVjpOnPool(1, model, a, 9, o, eps1, vjp1, ws);
  dse::test::noiseAndVjpOnPool(2, model, a, 9, o, eps2, vjp2, ws, &dispatched);
  EXPECT_TRUE(dispatched) << "the two-thread pool ran nothing";
  EXPECT_EQ(std::memcmp(eps1.data(), eps2.data(), sizeof(float) * eps1.size()), 0);
  EXPECT_EQ(std::memcmp(vjp1.data(), vjp2.data(), sizeof(float) * vjp1.size()), 0);
  EXPECT_GT(maxAbs(eps1), 0.1f);
  EXPECT_GT(maxAbs(vjp1), 0.1f);
}

TEST(ConvUnetDenoiser, OneAndTwoThreadsTrainIdenticalBits) {
  Batch<double> trajectories = randomBatch<double>(300, kSmall.actionDim(), 1), observations = trajectories.leftCols(2);
  const auto train = [&] {
    Rng init(2);
    ConvUnetDenoiser<float> model(kSmall, init);
    dse::DdpmTrainerOptions options;
    options.steps = 5;
    options.batch_size = 200;  // 2 chunks
    options.seed = 9;
    dse::DdpmTrainer trainer(model, BetaSchedule::cosine(100), trajectories, observations, options);
    trainer.train();
    return model.parameters();
  };
  bool dispatched = false;
  const Vector<float> one = dse::test::onPool(1, train), two = dse::test::onPool(2, train, &dispatched);
  EXPECT_TRUE(dispatched) << "the two-thread pool ran nothing";
  ASSERT_EQ(one.size(), two.size());
  EXPECT_EQ(std::memcmp(one.data(), two.data(), sizeof(float) * static_cast<std::size_t>(one.size())), 0);
  Rng init(2);
  EXPECT_NE(one, ConvUnetDenoiser<float>(kSmall, init).parameters());  // training moved them
}

TEST(ConvUnetDenoiser, WorkspaceIsReusedWithoutReallocation) {
  const ConvUnetDenoiser<float> model = perturbedModel<float>(kDeep, 13);
  const Index d = kDeep.actionDim();
  const Batch<float> a = randomBatch<float>(64, d, 1);
  Batch<float> eps(64, d), grad(64, d);
  const Batch<float> none(0, 0);
  ConvUnetDenoiser<float>::Workspace ws;
  model.noiseVjp(a, 1, none, a, grad, ws);
  const auto storage = [&] {
    std::vector<const float*> p{ws.input.data(),     ws.output.data(),    ws.columns.data(),
                                ws.d_columns.data(), ws.final_act.data(), ws.condition.data()};
    for (const auto& g : ws.gradients) p.push_back(g.data());
    for (const auto& b : ws.blocks)
      p.insert(p.end(), {b.normed1.data(), b.act1.data(), b.modulated.data(), b.out.data()});
    for (const auto& m : ws.upsampled) p.push_back(m.data());
    for (const auto& m : ws.concatenated) p.push_back(m.data());
    return p;
  };
  const std::vector<const float*> before = storage();
  model.predictNoise(a, 2, none, eps, ws);
  model.noiseVjp(a.topRows(20), 3, none, a.topRows(20), grad.topRows(20), ws);
  model.noiseVjp(a, 4, none, a, grad, ws);
  EXPECT_EQ(storage(), before);
}

TEST(ConvUnetDenoiser, InitialisationIsPyTorchsAndSeeded) {
  Rng rng_a(5), rng_b(5), rng_c(6);
  const ConvUnetDenoiser<double> a(kDefault, rng_a), b(kDefault, rng_b), c(kDefault, rng_c);
  EXPECT_EQ(a.parameters(), b.parameters());
  EXPECT_NE(a.parameters(), c.parameters());
  // Walk the documented layout through the naive evaluation.
  NaiveUnet naive(kDefault, a.parameters());
  const Batch<double> x = randomBatch<double>(1, kDefault.actionDim(), 1), o = randomBatch<double>(1, 7, 2);
  static_cast<void>(naive(x.data(), 3.0, o.data()));
  const Vector<double>& p = a.parameters();
  Index covered = 0, uniform_segments = 0;
  for (const NaiveUnet::Segment& s : naive.segments) {
    const auto v = p.segment(s.offset, s.size);
    covered += s.size;
    if (s.kind == NaiveUnet::Kind::kGamma) {
      EXPECT_EQ(v, Vector<double>::Ones(s.size)) << "gamma at " << s.offset;
    } else if (s.kind == NaiveUnet::Kind::kBeta) {
      EXPECT_EQ(maxAbs(v), 0.0) << "beta at " << s.offset;
    } else {
      ++uniform_segments;
      const double bound = 1.0 / std::sqrt(static_cast<double>(s.fan_in));
      EXPECT_LE(maxAbs(v), bound) << "segment at " << s.offset;
      if (s.size < 4096) continue;
      // Uniform on [-bound, bound): tolerances of 5 standard errors of the sample mean and variance.
      const double mean = v.mean(), var = (v.array() - mean).square().mean();
      const auto n = static_cast<double>(s.size);
      EXPECT_NEAR(mean, 0.0, 5.0 * bound / std::sqrt(3.0 * n)) << "segment at " << s.offset;
      EXPECT_NEAR(var / (bound * bound / 3.0), 1.0, 5.0 * std::sqrt(0.8 / n)) << "segment at " << s.offset;
    }
  }
  EXPECT_EQ(covered, p.size());
  EXPECT_GT(uniform_segments, 50);
}

TEST(ConvUnetDenoiser, HugeActivationsStayFinite) {
  const ConvUnetDenoiser<float> model = perturbedModel<float>(kSmall, 14, 30.0);
  const Batch<float> a = randomBatch<float>(8, 16, 1, 100.0);
  const Batch<float> o = randomBatch<float>(8, 2, 2, 100.0);
  Batch<float> eps(8, 16), grad(8, 16);
  ConvUnetDenoiser<float>::Workspace ws;
  model.predictNoise(a, 3, o, eps, ws);
  model.noiseVjp(a, 3, o, a, grad, ws);
  EXPECT_TRUE(eps.allFinite());
  EXPECT_TRUE(grad.allFinite());
  EXPECT_GT(maxAbs(ws.blocks[0].film.topRows(8)), 1e3f);  // FiLM and the convolutions really saw huge values
}

TEST(ConvUnetDenoiser, RejectsBadArguments) {
  const ConvUnetArchitecture observes_three{4, 3, 3, 4, 2, 3, 2, 4};
  EXPECT_TRUE(dse::testing::trainableModelRejectsBadArguments(perturbedModel<double>(observes_three, 1)));
  const ConvUnetDenoiser<double> model = perturbedModel<double>(observes_three, 1);
  ConvUnetDenoiser<double>::Workspace ws;
  // An empty batch is a no-op.
  Batch<double> none(0, 12);
  EXPECT_NO_THROW(model.predictNoise(none, 0, Batch<double>(0, 3), none, ws));
  EXPECT_NO_THROW(model.noiseVjp(none, 0, Batch<double>(0, 3), none, none, ws));
}

// ---------------------------------------------------------------------------------------------
// The policy file and the policy.

template <class Scalar>
DiffusionPolicy<ConvUnetDenoiser<Scalar>> makePolicy(std::uint64_t seed = 1) {
  Eigen::VectorXd shift(2), scale(2);
  shift << 0.25, -1.5;
  scale << 2.0, 0.125;
  return {perturbedModel<Scalar>(kSmall, seed), BetaSchedule::cosine(10),
          Normalizer(Normalizer::Kind::kMinMax, shift, scale), 8, 2};
}

template <class Scalar>
void expectRoundTripExact() {
  using Model = ConvUnetDenoiser<Scalar>;
  const auto policy = makePolicy<Scalar>();
  const std::string bytes = dse::encodePolicy(policy);
  const auto loaded = dse::decodePolicy<Model>(bytes);
  const Vector<Scalar>& a = policy.model().parameters();
  const Vector<Scalar>& b = loaded.model().parameters();
  ASSERT_EQ(a.size(), b.size());
  EXPECT_EQ(std::memcmp(a.data(), b.data(), sizeof(Scalar) * static_cast<std::size_t>(a.size())), 0);
  EXPECT_EQ(loaded.model().architecture(), kSmall);
  EXPECT_EQ(loaded.normalizer(), policy.normalizer());
  EXPECT_EQ(loaded.schedule(), policy.schedule());
  EXPECT_EQ(loaded.horizon(), 8);
  EXPECT_EQ(dse::encodePolicy(loaded), bytes);
  // The loaded model predicts the same bits.
  const Batch<Scalar> x = randomBatch<Scalar>(5, 16, 1), o = randomBatch<Scalar>(5, 2, 2);
  Batch<Scalar> e1(5, 16), e2(5, 16);
  typename Model::Workspace ws;
  policy.predictNoise(x, 7, o, e1, ws);
  loaded.predictNoise(x, 7, o, e2, ws);
  EXPECT_EQ(e1, e2);
  EXPECT_GT(e1.cwiseAbs().maxCoeff(), Scalar(0.1));
}

TEST(ConvUnetPolicyFile, RoundTripIsExact) {
  expectRoundTripExact<float>();
  expectRoundTripExact<double>();
}

TEST(ConvUnetPolicyFile, SavesAndLoadsThroughTheFileSystem) {
  const auto path = std::filesystem::temp_directory_path() /
                    ("dse_conv_unet_policy_" + std::to_string(static_cast<long>(::getpid())) + ".dsepol");
  const auto policy = makePolicy<float>(4);
  dse::savePolicy(policy, path);
  const auto loaded = dse::loadPolicy<ConvUnetDenoiser<float>>(path);
  std::filesystem::remove(path);
  EXPECT_EQ(loaded.model().parameters(), policy.model().parameters());
  EXPECT_EQ(loaded.model().architecture(), kSmall);
  const Batch<float> x = randomBatch<float>(3, 16, 5), o = randomBatch<float>(3, 2, 6);
  Batch<float> e1(3, 16), e2(3, 16);
  ConvUnetDenoiser<float>::Workspace ws;
  policy.predictNoise(x, 2, o, e1, ws);
  loaded.predictNoise(x, 2, o, e2, ws);
  EXPECT_EQ(e1, e2);
}

TEST(ConvUnetPolicyFile, IsNotAnMlpFileAndRejectsAnInvalidArchitecture) {
  const std::string bytes = dse::encodePolicy(makePolicy<float>());
  try {
    static_cast<void>(dse::decodePolicy<dse::MlpDenoiser<float>>(bytes, "unet.bin"));
    ADD_FAILURE() << "a conv_unet1d file loaded as an MLP";
  } catch (const dse::ParseError& e) {
    EXPECT_NE(std::string(e.what()).find("'conv_unet1d', but the requested model type is 'mlp'"), std::string::npos)
        << e.what();
  }
  // The hyper-parameters are stored as consecutive i64: find them and make kernel_size (the 6th) even.
  std::string hyper;
  for (const std::int64_t v : kSmall.hyperParameters()) dse::appendLittleEndian<std::int64_t>(hyper, v);
  std::string bad = bytes;
  const std::size_t at = bad.find(hyper);
  ASSERT_NE(at, std::string::npos);
  ASSERT_EQ(bad.find(hyper, at + 1), std::string::npos);
  std::string le;
  dse::appendLittleEndian<std::int64_t>(le, 4);
  bad.replace(at + 8 * 5, 8, le);
  le.clear();
  dse::appendLittleEndian<std::uint32_t>(le, dse::crc32(std::string_view(bad).substr(0, bad.size() - 4)));
  bad.replace(bad.size() - 4, 4, le);
  try {
    static_cast<void>(dse::decodePolicy<ConvUnetDenoiser<float>>(bad, "p.bin"));
    ADD_FAILURE() << "an even kernel was accepted";
  } catch (const dse::ParseError& e) {
    EXPECT_NE(std::string(e.what()).find("kernel_size = 4 is not odd"), std::string::npos) << e.what();
  }
}

TEST(ConvUnetPolicy, TheModelsHorizonMustBeThePolicys) {
  // Horizon 16 x dof 14 and horizon 32 x dof 7 are both 224 entries a row.
  const ConvUnetDenoiser<float> unet(ConvUnetArchitecture{16, 14, 7, 8, 2, 3, 2, 4});
  ASSERT_EQ(unet.actionDim(), 32 * 7);
  EXPECT_EQ(dse::declaredHorizon(unet), 16);
  EXPECT_THROW(DiffusionPolicy<ConvUnetDenoiser<float>>(unet, BetaSchedule::cosine(10), Normalizer::identity(7), 32, 7),
               dse::DimensionMismatch);
}

// ---------------------------------------------------------------------------------------------

TEST(ConvUnetTraining, DdpmTrainerLowersTheLossOnSmoothTrajectories) {
  using Model = ConvUnetDenoiser<float>;
  // Smooth joint motions q_j(k) = c_j + a_j sin(2 pi f_j k / (H - 1) + phi_j), the observation
  // being the first waypoint.
  const ConvUnetArchitecture arch{16, 2, 2, 16, 2, 3, 4, 16};
  const auto smooth = [&](Index n, std::uint64_t seed, Batch<double>& trajectories, Batch<double>& observations) {
    trajectories.resize(n, arch.actionDim());
    observations.resize(n, 2);
    Rng rng(seed);
    for (Index i = 0; i < n; ++i)
      for (Index j = 0; j < 2; ++j) {
        const double c = rng.uniform(-0.5, 0.5), amp = rng.uniform(0.2, 0.5), f = rng.uniform(0.25, 1.0),
                     phi = rng.uniform(0.0, 2.0 * std::numbers::pi);
        for (Index k = 0; k < arch.horizon; ++k)
          trajectories(i, k * 2 + j) =
              c + amp * std::sin(2.0 * std::numbers::pi * f * static_cast<double>(k) / 15.0 + phi);
        observations(i, j) = trajectories(i, j);
      }
  };
  Batch<double> trajectories, observations;
  smooth(2000, 1, trajectories, observations);
  const BetaSchedule schedule = BetaSchedule::cosine(100);
  Rng init(2);
  Model model(arch, init);

  // The loss of the untrained model on held-out draws, then after training, on the same draws.
  Batch<double> held_a0, held_obs;
  smooth(1024, 7, held_a0, held_obs);
  Rng rng(5);
  std::vector<int> t(1024);
  Batch<float> noise(1024, arch.actionDim());
  for (Index i = 0; i < 1024; ++i) {
    t[static_cast<std::size_t>(i)] = static_cast<int>(rng.below(100));
    for (Index k = 0; k < arch.actionDim(); ++k) noise(i, k) = static_cast<float>(rng.normal());
  }
  dse::DdpmLossWorkspace<Model> ws;
  const auto heldOutLoss = [&] {
    return dse::ddpmLoss(model, schedule, held_a0.cast<float>(), held_obs.cast<float>(), t, noise, ws);
  };
  const double before = heldOutLoss();

  dse::DdpmTrainerOptions options;
  options.steps = 300;
  options.batch_size = 64;
  options.learning_rate = 3e-3;
  options.warmup_steps = 20;
  options.min_learning_rate = 3e-4;
  options.seed = 3;
  dse::DdpmTrainer trainer(model, schedule, trajectories, observations, options);
  const double first = trainer.step();
  const dse::TrainingSummary summary = trainer.train();
  const double after = heldOutLoss();
  std::printf(
      "conv U-Net training: held-out loss %.4f before, %.4f after %lld steps (first minibatch %.4f, "
      "smoothed %.4f, %.1f s)\n",
      before, after, summary.steps, first, summary.smoothed_loss, summary.seconds);
  EXPECT_GT(before, 0.5);
  EXPECT_LT(after, 0.3 * before);
  EXPECT_LT(summary.smoothed_loss, 0.4 * first);
}

}  // namespace
