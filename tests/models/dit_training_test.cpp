// The DiT denoiser in the rest of the stack, unchanged: the policy file, compositions with an MLP,
// and the DDPM trainer.

#include <gtest/gtest.h>

#include "pool_runs.hpp"
#include "random_batch.hpp"

#include <unistd.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Eigenvalues>

#include "dse/diffusion/composition.hpp"
#include "dse/io/crc32.hpp"
#include "dse/io/little_endian.hpp"
#include "dse/models/dit_denoiser.hpp"
#include "dse/models/mlp_denoiser.hpp"
#include "dse/persistence/policy_file.hpp"
#include "dse/thread_pool.hpp"
#include "dse/training/ddpm_loss.hpp"
#include "dse/training/ddpm_trainer.hpp"

namespace {

using dse::Batch;
using dse::BetaSchedule;
using dse::DiffusionPolicy;
using dse::DitArchitecture;
using dse::DitDenoiser;
using dse::Index;
using dse::Normalizer;
using dse::Rng;
using dse::Vector;

static_assert(dse::PersistentModel<DitDenoiser<float>>);
static_assert(dse::PersistentModel<DitDenoiser<double>>);

// horizon 3 x dof 2, conditioned on the initial configuration (2).
const DitArchitecture kArch{3, 2, 2, 8, 2, 2, 2, 4};

template <class Scalar>
DitDenoiser<Scalar> perturbedModel(const DitArchitecture& arch, std::uint64_t seed) {
  DitDenoiser<Scalar> model(arch);
  Rng rng(seed);
  Vector<Scalar> p(model.numParameters());
  for (Index i = 0; i < p.size(); ++i) p[i] = static_cast<Scalar>(0.3 * rng.normal());
  model.setParameters(p);
  return model;
}

template <class Scalar>
DiffusionPolicy<DitDenoiser<Scalar>> makePolicy(std::uint64_t seed = 1) {
  Eigen::VectorXd shift(2), scale(2);
  shift << 0.25, -1.5;
  scale << 2.0, 0.125;
  return {perturbedModel<Scalar>(kArch, seed), BetaSchedule::cosine(10),
          Normalizer(Normalizer::Kind::kMinMax, shift, scale), 3, 2};
}

using dse::test::randomBatch;

std::string parseErrorOf(auto&& decode) {
  try {
    decode();
  } catch (const dse::ParseError& e) {
    return e.what();
  }
  return "(no ParseError)";
}

template <class Scalar>
void expectRoundTripExact() {
  using Model = DitDenoiser<Scalar>;
  const auto policy = makePolicy<Scalar>();
  const std::string bytes = dse::encodePolicy(policy);
  const auto loaded = dse::decodePolicy<Model>(bytes);
  const Vector<Scalar>& a = policy.model().parameters();
  const Vector<Scalar>& b = loaded.model().parameters();
  ASSERT_EQ(a.size(), b.size());
  EXPECT_EQ(std::memcmp(a.data(), b.data(), sizeof(Scalar) * static_cast<std::size_t>(a.size())), 0);
  EXPECT_EQ(loaded.model().architecture(), kArch);
  EXPECT_EQ(loaded.normalizer(), policy.normalizer());
  EXPECT_EQ(loaded.schedule(), policy.schedule());
  EXPECT_EQ(loaded.horizon(), 3);
  EXPECT_EQ(loaded.dof(), 2);
  EXPECT_EQ(dse::encodePolicy(loaded), bytes);
  // magic 8 + version 4 + tag 4 + 3 + count 4 + 8 hyper-parameters + scalar size 4 + shapes 24 +
  // normaliser 4 + 8 + 2 x 16 + schedule 4 + 8 + 10 x 8 + parameters 8 + P x scalar + CRC 4.
  EXPECT_EQ(bytes.size(), 8 + 4 + 4 + 3 + 4 + 64 + 4 + 24 + 4 + 8 + 32 + 24 + 4 + 8 + 80 + 8 +
                              sizeof(Scalar) * static_cast<std::size_t>(kArch.numParameters()) + 4);
  // The loaded model predicts the same bits.
  const Batch<Scalar> x = randomBatch<Scalar>(5, 6, 1), o = randomBatch<Scalar>(5, 2, 2);
  Batch<Scalar> e1(5, 6), e2(5, 6);
  typename Model::Workspace ws;
  policy.predictNoise(x, 7, o, e1, ws);
  loaded.predictNoise(x, 7, o, e2, ws);
  EXPECT_EQ(e1, e2);
  EXPECT_GT(e1.cwiseAbs().maxCoeff(), Scalar(0.1));
}

TEST(DitPolicyFile, RoundTripIsExact) {
  expectRoundTripExact<float>();
  expectRoundTripExact<double>();
}

TEST(DitPolicyFile, SavesAndLoadsThroughTheFileSystem) {
  const auto path = std::filesystem::temp_directory_path() /
                    ("dse_dit_policy_" + std::to_string(static_cast<long>(::getpid())) + ".dsepol");
  const auto policy = makePolicy<float>(4);
  dse::savePolicy(policy, path);
  const auto loaded = dse::loadPolicy<DitDenoiser<float>>(path);
  std::filesystem::remove(path);
  EXPECT_EQ(loaded.model().parameters(), policy.model().parameters());
  EXPECT_EQ(loaded.model().architecture(), kArch);
}

TEST(DitPolicyFile, ADitFileIsNotAnMlpAndViceVersa) {
  const std::string dit = dse::encodePolicy(makePolicy<float>());
  const std::string as_mlp =
      parseErrorOf([&] { static_cast<void>(dse::decodePolicy<dse::MlpDenoiser<float>>(dit, "dit.bin")); });
  EXPECT_NE(as_mlp.find("dit.bin"), std::string::npos) << as_mlp;
  EXPECT_NE(as_mlp.find("architecture.tag"), std::string::npos) << as_mlp;
  EXPECT_NE(as_mlp.find("'dit'"), std::string::npos) << as_mlp;

  Rng rng(2);
  const DiffusionPolicy<dse::MlpDenoiser<float>> mlp(dse::MlpDenoiser<float>(dse::MlpArchitecture{6, 2, 8, 2, 4}, rng),
                                                     BetaSchedule::cosine(10), Normalizer::identity(2), 3, 2);
  const std::string mlp_bytes = dse::encodePolicy(mlp);
  const std::string as_dit =
      parseErrorOf([&] { static_cast<void>(dse::decodePolicy<DitDenoiser<float>>(mlp_bytes, "mlp.bin")); });
  EXPECT_NE(as_dit.find("'mlp', but the requested model type is 'dit'"), std::string::npos) << as_dit;
}

TEST(DitPolicyFile, InvalidHyperParametersAreAParseError) {
  std::string bytes = dse::encodePolicy(makePolicy<float>());
  // heads is hyper-parameter 5, after magic, version, tag length, "dit" and the count.
  const std::size_t heads_at = 8 + 4 + 4 + 3 + 4 + 8 * 5;
  ASSERT_EQ(dse::loadLittleEndian<std::int64_t>(bytes.data() + heads_at), 2);
  std::string le;
  dse::appendLittleEndian<std::int64_t>(le, 3);  // does not divide hidden = 8
  bytes.replace(heads_at, 8, le);
  le.clear();
  dse::appendLittleEndian<std::uint32_t>(le, dse::crc32(std::string_view(bytes).substr(0, bytes.size() - 4)));
  bytes.replace(bytes.size() - 4, 4, le);
  const std::string error =
      parseErrorOf([&] { static_cast<void>(dse::decodePolicy<DitDenoiser<float>>(bytes, "p.bin")); });
  EXPECT_NE(error.find("architecture.hyper-parameters"), std::string::npos) << error;
  EXPECT_NE(error.find("heads = 3"), std::string::npos) << error;
}

TEST(DitComposition, ComposesWithAnMlpUnchanged) {
  using Dit = DiffusionPolicy<DitDenoiser<double>>;
  using Mlp = DiffusionPolicy<dse::MlpDenoiser<double>>;
  const Dit dit = makePolicy<double>(3);
  Rng rng(4);
  const Mlp mlp(dse::MlpDenoiser<double>(dse::MlpArchitecture{6, 2, 16, 2, 4}, rng), BetaSchedule::cosine(10),
                dit.normalizer(), 3, 2);
  const dse::Composition<Dit, Mlp> composed(Eigen::Vector2d(0.25, 0.75), dit, mlp);
  const Batch<double> x = randomBatch<double>(6, 6, 1), o = randomBatch<double>(6, 2, 2),
                      cot = randomBatch<double>(6, 6, 3);
  Batch<double> e_dit(6, 6), e_mlp(6, 6), e(6, 6), g_dit(6, 6), g_mlp(6, 6), g(6, 6);
  Dit::Workspace ws_dit;
  Mlp::Workspace ws_mlp;
  dse::WorkspaceOf<dse::Composition<Dit, Mlp>> ws;
  dit.predictNoise(x, 4, o, e_dit, ws_dit);
  mlp.predictNoise(x, 4, o, e_mlp, ws_mlp);
  composed.predictNoise(x, 4, o, e, ws);
  EXPECT_LT((e - (0.25 * e_dit + 0.75 * e_mlp)).cwiseAbs().maxCoeff(), 1e-14);
  dit.noiseVjp(x, 4, o, cot, g_dit, ws_dit);
  mlp.noiseVjp(x, 4, o, cot, g_mlp, ws_mlp);
  composed.noiseVjp(x, 4, o, cot, g, ws);
  EXPECT_LT((g - (0.25 * g_dit + 0.75 * g_mlp)).cwiseAbs().maxCoeff(), 1e-14);
  EXPECT_GT(e_dit.cwiseAbs().maxCoeff(), 0.1);
  EXPECT_THROW(composed.predictNoise(x, 10, o, e, ws), dse::InvalidArgument);  // t >= T = 10
}

TEST(DitPolicy, TheModelsHorizonMustBeThePolicys) {
  static_assert(dse::DeclaresHorizon<DitDenoiser<float>>);
  static_assert(!dse::DeclaresHorizon<dse::MlpDenoiser<float>>);
  // Horizon 16 x dof 14 and horizon 32 x dof 7 are both 224 entries a row, and the DiT's
  // observation size (7) is free: only the declared horizon tells the two shapes apart.
  const DitDenoiser<float> dit(DitArchitecture{16, 14, 7, 8, 1, 2, 2, 4});
  ASSERT_EQ(dit.actionDim(), 32 * 7);
  EXPECT_EQ(dse::declaredHorizon(dit), 16);
  const Normalizer normalizer = Normalizer::identity(7);
  try {
    const DiffusionPolicy<DitDenoiser<float>> policy(dit, BetaSchedule::cosine(10), normalizer, 32, 7);
    ADD_FAILURE() << "a DiT of horizon 16 was accepted into a policy of horizon 32";
  } catch (const dse::DimensionMismatch& e) {
    EXPECT_NE(std::string(e.what()).find("horizon is 16"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("horizon is 32"), std::string::npos) << e.what();
  }
  const DitDenoiser<float> matching(DitArchitecture{32, 7, 7, 8, 1, 2, 2, 4});
  EXPECT_EQ(DiffusionPolicy<DitDenoiser<float>>(matching, BetaSchedule::cosine(10), normalizer, 32, 7).horizon(), 32);
  // The MLP declares no horizon: only actionDim is checked.
  Rng rng(2);
  const dse::MlpDenoiser<float> mlp(dse::MlpArchitecture{32 * 7, 7, 8, 1, 4}, rng);
  EXPECT_EQ(dse::declaredHorizon(mlp), 0);
  EXPECT_NO_THROW(DiffusionPolicy<dse::MlpDenoiser<float>>(mlp, BetaSchedule::cosine(10), normalizer, 32, 7));
}

TEST(DitTraining, OneAndTwoThreadsTrainIdenticalBits) {
  const DitArchitecture arch{4, 2, 2, 16, 2, 2, 2, 8};
  Batch<double> trajectories = randomBatch<double>(300, 8, 1), observations = trajectories.leftCols(2);
  const auto train = [&] {
    Rng init(2);
    DitDenoiser<float> model(arch, init);
    dse::DdpmTrainerOptions o;
    o.steps = 5;
    o.batch_size = 200;  // 4 chunks of 50 rows
    o.seed = 9;
    dse::DdpmTrainer trainer(model, BetaSchedule::cosine(100), trajectories, observations, o);
    trainer.train();
    return model.parameters();
  };
  bool dispatched = false;
  const Vector<float> one = dse::test::onPool(1, train), two = dse::test::onPool(2, train, &dispatched);
  EXPECT_TRUE(dispatched) << "the two-thread pool ran nothing";
  ASSERT_EQ(one.size(), two.size());
  EXPECT_EQ(std::memcmp(one.data(), two.data(), sizeof(float) * static_cast<std::size_t>(one.size())), 0);
  Rng init(2);
  EXPECT_NE(one, DitDenoiser<float>(arch, init).parameters());  // training moved them
}

// Trajectories of 2 waypoints of a 2-D Gaussian, the second correlated with the first:
//   w0 = m0 + 0.4 z0,   w1 = 0.9 w0 + m1 + 0.15 z1,   z ~ N(0, I),
// so a_0 = mu + A z with the 4 x 4 matrix A below and Sigma = A A^T. For Gaussian data the best
// noise prediction is linear: E[eps | a_t] = sqrt(1 - ab) (ab Sigma + (1 - ab) I)^-1 (a_t - sqrt(ab) mu).
struct GaussianTrajectories {
  Eigen::Vector4d mu;
  Eigen::Matrix4d a;
  GaussianTrajectories() {
    const Eigen::Vector2d m0(0.8, -0.5), m1(0.3, 0.3);
    mu << m0, 0.9 * m0 + m1;
    a.setZero();
    a.topLeftCorner<2, 2>() = 0.4 * Eigen::Matrix2d::Identity();
    a.bottomLeftCorner<2, 2>() = 0.9 * 0.4 * Eigen::Matrix2d::Identity();
    a.bottomRightCorner<2, 2>() = 0.15 * Eigen::Matrix2d::Identity();
  }
  Batch<double> sample(Index rows, std::uint64_t seed) const {
    Rng rng(seed);
    Batch<double> out(rows, 4);
    for (Index i = 0; i < rows; ++i) {
      Eigen::Vector4d z;
      for (int k = 0; k < 4; ++k) z[k] = rng.normal();
      out.row(i) = (mu + a * z).transpose();
    }
    return out;
  }
};

TEST(DitTraining, DdpmTrainerLearnsCorrelatedWaypointsToNearTheBayesOptimum) {
  using Model = DitDenoiser<float>;
  const BetaSchedule schedule = BetaSchedule::cosine(100);
  const GaussianTrajectories data;
  const Batch<double> trajectories = data.sample(4000, 1);
  const DitArchitecture arch{2, 2, 0, 32, 2, 2, 2, 16};
  Rng init(2);
  Model model(arch, init);
  dse::DdpmTrainerOptions o;
  o.steps = 1500;
  o.batch_size = 128;
  o.learning_rate = 3e-3;
  o.warmup_steps = 50;
  o.min_learning_rate = 1e-4;
  o.seed = 3;
  dse::DdpmTrainer trainer(model, schedule, trajectories, Batch<double>(4000, 0), o);
  const double first = trainer.step();
  EXPECT_NEAR(first, 1.0, 0.15);  // a fresh DiT predicts 0: the loss is the noise's mean square
  trainer.train();

  // Held-out evaluation on fresh samples, steps and noise: the trained model against the exact
  // posterior mean of the noise on the same draws.
  const Index rows = 8192;
  const Batch<double> a0 = data.sample(rows, 4);
  Rng rng(5);
  std::vector<int> t(static_cast<std::size_t>(rows));
  Batch<double> eps(rows, 4);
  for (Index i = 0; i < rows; ++i) {
    t[static_cast<std::size_t>(i)] = static_cast<int>(rng.below(100));
    for (int k = 0; k < 4; ++k) eps(i, k) = rng.normal();
  }
  dse::DdpmLossWorkspace<Model> ws;
  const double trained =
      dse::ddpmLoss(model, schedule, a0.cast<float>(), Batch<float>(rows, 0), t, eps.cast<float>(), ws);
  const Eigen::Matrix4d sigma = data.a * data.a.transpose();
  double oracle = 0.0;
  for (Index i = 0; i < rows; ++i) {
    const double ab = schedule.alphaBar(t[static_cast<std::size_t>(i)]);
    const Eigen::Vector4d x = std::sqrt(ab) * a0.row(i).transpose() + std::sqrt(1 - ab) * eps.row(i).transpose();
    const Eigen::Matrix4d cov = ab * sigma + (1 - ab) * Eigen::Matrix4d::Identity();
    const Eigen::Vector4d best = std::sqrt(1 - ab) * cov.ldlt().solve(x - std::sqrt(ab) * data.mu);
    oracle += (best - eps.row(i).transpose()).squaredNorm();
  }
  oracle /= static_cast<double>(rows * 4);
  // Measured: the first minibatch 0.921, trained 0.2157 against the optimum 0.2140 on these draws.
  EXPECT_LT(trained, first / 4.0) << trained;
  EXPECT_LT(trained, 1.05 * oracle) << trained << " vs the optimum " << oracle;
  EXPECT_GT(trained, 0.97 * oracle) << trained << " vs the optimum " << oracle;
}

}  // namespace
