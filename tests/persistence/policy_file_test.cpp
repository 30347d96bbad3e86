#include "dse/persistence/policy_file.hpp"

#include <gtest/gtest.h>

#include <unistd.h>

#include <cstring>
#include <filesystem>
#include <limits>
#include <string>
#include <vector>

#include "dse/io/crc32.hpp"
#include "dse/io/little_endian.hpp"
#include "dse/models/mlp_denoiser.hpp"
#include "dse/training/ddpm_trainer.hpp"

namespace {

using dse::Batch;
using dse::BetaSchedule;
using dse::DiffusionPolicy;
using dse::Index;
using dse::MlpArchitecture;
using dse::MlpDenoiser;
using dse::Normalizer;
using dse::Rng;
using dse::Vector;

static_assert(dse::PersistentModel<MlpDenoiser<float>>);
static_assert(dse::PersistentModel<MlpDenoiser<double>>);

// horizon 3 x dof 2, conditioned on the initial configuration (2).
const MlpArchitecture kArch{6, 2, 8, 2, 4};

template <class Scalar>
DiffusionPolicy<MlpDenoiser<Scalar>> makePolicy(std::uint64_t seed = 1) {
  Rng rng(seed);
  Eigen::VectorXd shift(2), scale(2);
  shift << 0.25, -1.5;
  scale << 2.0, 0.125;
  return {MlpDenoiser<Scalar>(kArch, rng), BetaSchedule::cosine(10),
          Normalizer(Normalizer::Kind::kMinMax, shift, scale), 3, 2};
}

// Byte offsets of the documented layout, computed here independently of the implementation.
struct Layout {
  std::size_t version = 8, tag_length = 12, tag = 16, hyper_count, hyper, scalar_size, horizon, dof, obs_dim,
              normaliser_kind, normaliser_dim, shift, scale, basis_kind, basis_coefficients, standard_kind,
              standard_dim, standard_shift, schedule_kind, schedule_steps, betas, param_count, params, checksum, end;
};
Layout layoutOf(std::size_t tag_length, std::size_t num_hyper, std::size_t dim, std::size_t steps,
                std::size_t num_params, std::size_t scalar_size, std::size_t standard = 0) {
  Layout l;
  l.hyper_count = l.tag + tag_length;
  l.hyper = l.hyper_count + 4;
  l.scalar_size = l.hyper + 8 * num_hyper;
  l.horizon = l.scalar_size + 4;
  l.dof = l.horizon + 8;
  l.obs_dim = l.dof + 8;
  l.normaliser_kind = l.obs_dim + 8;
  l.normaliser_dim = l.normaliser_kind + 4;
  l.shift = l.normaliser_dim + 8;
  l.scale = l.shift + 8 * dim;
  l.basis_kind = l.scale + 8 * dim;
  l.basis_coefficients = l.basis_kind + 4;
  l.standard_kind = l.basis_coefficients + 8;
  l.standard_dim = l.standard_kind + 4;
  l.standard_shift = l.standard_dim + 8;
  l.schedule_kind = l.standard_shift + 16 * standard;
  l.schedule_steps = l.schedule_kind + 4;
  l.betas = l.schedule_steps + 8;
  l.param_count = l.betas + 8 * steps;
  l.params = l.param_count + 8;
  l.checksum = l.params + scalar_size * num_params;
  l.end = l.checksum + 4;
  return l;
}
const Layout kLayout = layoutOf(3, 5, 2, 10, static_cast<std::size_t>(kArch.numParameters()), 4);

template <class T>
void poke(std::string& bytes, std::size_t offset, T value) {
  std::string le;
  dse::appendLittleEndian<T>(le, value);
  bytes.replace(offset, sizeof(T), le);
}
// Rewrites the checksum so that only the edited field is wrong.
void reseal(std::string& bytes) {
  const std::size_t body = bytes.size() - 4;
  poke<std::uint32_t>(bytes, body, dse::crc32(std::string_view(bytes).substr(0, body)));
}

std::string parseErrorOf(const std::string& bytes) {
  try {
    static_cast<void>(dse::decodePolicy<MlpDenoiser<float>>(bytes, "policy.bin"));
  } catch (const dse::ParseError& e) {
    return e.what();
  }
  return "(no ParseError)";
}

template <class Scalar>
void expectRoundTripExact() {
  const auto policy = makePolicy<Scalar>();
  const std::string bytes = dse::encodePolicy(policy);
  const auto loaded = dse::decodePolicy<MlpDenoiser<Scalar>>(bytes);
  const Vector<Scalar>& a = policy.model().parameters();
  const Vector<Scalar>& b = loaded.model().parameters();
  ASSERT_EQ(a.size(), b.size());
  EXPECT_EQ(std::memcmp(a.data(), b.data(), sizeof(Scalar) * static_cast<std::size_t>(a.size())), 0);
  EXPECT_EQ(loaded.model().architecture(), kArch);
  EXPECT_EQ(loaded.normalizer(), policy.normalizer());
  EXPECT_EQ(loaded.schedule(), policy.schedule());
  EXPECT_EQ(loaded.schedule().kind(), BetaSchedule::Kind::kCosine);
  EXPECT_EQ(loaded.horizon(), 3);
  EXPECT_EQ(loaded.dof(), 2);
  EXPECT_EQ(dse::encodePolicy(loaded), bytes);
}

TEST(PolicyFile, RoundTripIsExact) {
  expectRoundTripExact<float>();
  expectRoundTripExact<double>();
  EXPECT_EQ(dse::encodePolicy(makePolicy<float>()).size(), kLayout.end);
  EXPECT_EQ(dse::encodePolicy(makePolicy<double>()).size(),
            layoutOf(3, 5, 2, 10, static_cast<std::size_t>(kArch.numParameters()), 8).end);
}

TEST(PolicyFile, FieldsSitWhereTheFormatSaysTheyDo) {
  const std::string bytes = dse::encodePolicy(makePolicy<float>());
  EXPECT_EQ(bytes.substr(0, 8), std::string("\x89"
                                            "DSEPOL\n",
                                            8));
  EXPECT_EQ(dse::loadLittleEndian<std::uint32_t>(bytes.data() + kLayout.version), 2u);
  EXPECT_EQ(dse::loadLittleEndian<std::uint32_t>(bytes.data() + kLayout.basis_kind), 0u);  // identity
  EXPECT_EQ(dse::loadLittleEndian<std::int64_t>(bytes.data() + kLayout.basis_coefficients), 3);
  EXPECT_EQ(dse::loadLittleEndian<std::int64_t>(bytes.data() + kLayout.standard_dim), 0);
  EXPECT_EQ(bytes.substr(kLayout.tag, 3), "mlp");
  EXPECT_EQ(dse::loadLittleEndian<std::int64_t>(bytes.data() + kLayout.hyper + 16), 8);  // width
  EXPECT_EQ(dse::loadLittleEndian<std::uint32_t>(bytes.data() + kLayout.scalar_size), 4u);
  EXPECT_EQ(dse::loadLittleEndian<std::int64_t>(bytes.data() + kLayout.horizon), 3);
  EXPECT_EQ(dse::loadLittleEndian<std::uint32_t>(bytes.data() + kLayout.normaliser_kind), 1u);
  EXPECT_EQ(dse::loadLittleEndian<double>(bytes.data() + kLayout.scale + 8), 0.125);
  EXPECT_EQ(dse::loadLittleEndian<std::uint32_t>(bytes.data() + kLayout.schedule_kind), 1u);
  EXPECT_EQ(dse::loadLittleEndian<double>(bytes.data() + kLayout.betas), BetaSchedule::cosine(10).beta(0));
  EXPECT_EQ(dse::loadLittleEndian<float>(bytes.data() + kLayout.params + 4 * 7),
            makePolicy<float>().model().parameters()[7]);
  EXPECT_EQ(dse::loadLittleEndian<std::uint32_t>(bytes.data() + kLayout.checksum),
            dse::crc32(std::string_view(bytes).substr(0, kLayout.checksum)));
}

TEST(PolicyFile, StoresTheTemporalBasisAndReadsVersion1) {
  // A policy on 2 standardised DCT coefficients of a 3-step horizon, 2 joints: actionDim 4.
  Rng rng(3);
  const MlpArchitecture arch{4, 2, 8, 2, 4};
  Eigen::VectorXd shift(4), scale(4);
  shift << 0.5, -0.25, 0.0, 0.125;
  scale << 1.5, 0.75, 2.0, 0.0625;
  const dse::TemporalBasis basis =
      dse::TemporalBasis::dct(3, 2).withStandardization(Normalizer(Normalizer::Kind::kGaussian, shift, scale));
  const DiffusionPolicy<MlpDenoiser<float>> policy(MlpDenoiser<float>(arch, rng), BetaSchedule::cosine(10),
                                                   Normalizer::identity(2), 3, 2, basis);
  const std::string bytes = dse::encodePolicy(policy);
  EXPECT_EQ(bytes.size(), layoutOf(3, 5, 2, 10, static_cast<std::size_t>(arch.numParameters()), 4, 4).end);
  const auto loaded = dse::decodePolicy<MlpDenoiser<float>>(bytes);
  EXPECT_EQ(loaded.basis(), basis);
  EXPECT_EQ(loaded.basis().kind(), dse::TemporalBasis::Kind::kDct);
  EXPECT_EQ(dse::encodePolicy(loaded), bytes);
  // A standardisation that does not match coefficients x dof is named.
  std::string bad = bytes;  // one coefficient per joint: 2 standardised entries, not the 4 stored
  poke<std::int64_t>(bad, kLayout.basis_coefficients, 1);
  reseal(bad);
  EXPECT_NE(parseErrorOf(bad).find("basis.standardisation"), std::string::npos) << parseErrorOf(bad);

  // Version 1 had no basis section and means the identity: drop the 24 bytes, mark it version 1.
  const std::string v2 = dse::encodePolicy(makePolicy<float>());
  std::string v1 = v2.substr(0, kLayout.basis_kind) + v2.substr(kLayout.schedule_kind);
  poke<std::uint32_t>(v1, kLayout.version, 1);
  reseal(v1);
  const auto old = dse::decodePolicy<MlpDenoiser<float>>(v1);
  EXPECT_EQ(old.basis(), dse::TemporalBasis::identity(3));
  EXPECT_EQ(old.model().parameters(), makePolicy<float>().model().parameters());
}

TEST(PolicyFile, SaveAndLoadThroughTheFileSystem) {
  const auto dir = std::filesystem::temp_directory_path() / ("dse_policy_test_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const auto path = dir / "policy.dsepolicy";
  const auto policy = makePolicy<float>(4);
  dse::savePolicy(policy, path);
  const auto loaded = dse::loadPolicy<MlpDenoiser<float>>(path);
  EXPECT_EQ(loaded.model().parameters(), policy.model().parameters());
  dse::savePolicy(makePolicy<float>(5), path);  // overwrites atomically
  EXPECT_EQ(dse::loadPolicy<MlpDenoiser<float>>(path).model().parameters(), makePolicy<float>(5).model().parameters());
  EXPECT_THROW(static_cast<void>(dse::loadPolicy<MlpDenoiser<float>>(dir / "missing.dsepolicy")), dse::IoError);
  EXPECT_THROW(dse::savePolicy(policy, dir / "no" / "such" / "dir.dsepolicy"), dse::IoError);
  std::filesystem::remove_all(dir);
}

TEST(PolicyFile, EveryTruncationIsAParseErrorNamingTheField) {
  const std::string bytes = dse::encodePolicy(makePolicy<float>());
  for (std::size_t n = 0; n < bytes.size(); ++n)
    EXPECT_THROW(static_cast<void>(dse::decodePolicy<MlpDenoiser<float>>(bytes.substr(0, n))), dse::ParseError) << n;
  const std::pair<std::size_t, const char*> boundaries[] = {
      {0, "magic"},
      {kLayout.version, "format version"},
      {kLayout.tag_length, "architecture.tag length"},
      {kLayout.hyper_count, "architecture.hyper-parameter count"},
      {kLayout.scalar_size, "architecture.scalar size"},
      {kLayout.horizon, "shapes.horizon"},
      {kLayout.normaliser_kind, "normaliser.kind"},
      {kLayout.shift, "normaliser.dimension"},  // the 2 entries no longer fit
      {kLayout.basis_kind, "basis.kind"},
      {kLayout.basis_coefficients, "basis.coefficients"},
      {kLayout.standard_kind, "basis.standardisation kind"},
      {kLayout.schedule_kind, "schedule.kind"},
      {kLayout.betas, "schedule.steps"},
      {kLayout.param_count, "parameters.count"},
      {kLayout.params, "parameters.count"},
      {kLayout.checksum, "checksum"},
  };
  for (const auto& [n, field] : boundaries) {
    const std::string what = parseErrorOf(bytes.substr(0, n));
    EXPECT_NE(what.find("policy.bin"), std::string::npos) << what;
    EXPECT_NE(what.find(field), std::string::npos) << "cut at " << n << ": " << what;
  }
}

TEST(PolicyFile, EveryFlippedByteIsAParseError) {
  const std::string bytes = dse::encodePolicy(makePolicy<float>());
  for (std::size_t i = 0; i < bytes.size(); ++i) {
    std::string corrupt = bytes;
    corrupt[i] = static_cast<char>(corrupt[i] ^ 0x10);
    EXPECT_THROW(static_cast<void>(dse::decodePolicy<MlpDenoiser<float>>(corrupt)), dse::ParseError) << i;
  }
  std::string in_params = bytes;
  in_params[kLayout.params + 101] ^= 0x01;
  EXPECT_NE(parseErrorOf(in_params).find("checksum"), std::string::npos);
  std::string in_betas = bytes;
  in_betas[kLayout.betas + 3] ^= 0x40;
  EXPECT_NE(parseErrorOf(in_betas).find("checksum"), std::string::npos);
}

TEST(PolicyFile, RejectsForeignAndMismatchedFiles) {
  const std::string bytes = dse::encodePolicy(makePolicy<float>());
  std::string magic = bytes;
  magic[1] = 'X';
  EXPECT_NE(parseErrorOf(magic).find("not a dse policy file"), std::string::npos);
  std::string future = bytes;
  poke<std::uint32_t>(future, kLayout.version, 3);
  EXPECT_NE(parseErrorOf(future).find("newer"), std::string::npos);

  std::string other = bytes;
  other.replace(kLayout.tag, 3, "dit");
  reseal(other);
  EXPECT_NE(parseErrorOf(other).find("architecture.tag"), std::string::npos) << parseErrorOf(other);

  EXPECT_THROW(static_cast<void>(dse::decodePolicy<MlpDenoiser<float>>(dse::encodePolicy(makePolicy<double>()))),
               dse::ParseError);  // float64 file, float32 model

  std::string wider = bytes;  // width 9: a valid architecture with more parameters than stored
  poke<std::int64_t>(wider, kLayout.hyper + 16, 9);
  reseal(wider);
  EXPECT_NE(parseErrorOf(wider).find("parameters.count"), std::string::npos) << parseErrorOf(wider);

  std::string horizon = bytes;  // 4 x 2 waypoints, but the network's action_dim is 6
  poke<std::int64_t>(horizon, kLayout.horizon, 4);
  poke<std::int64_t>(horizon, kLayout.basis_coefficients, 4);  // the identity basis of horizon 4
  reseal(horizon);
  EXPECT_NE(parseErrorOf(horizon).find("shapes"), std::string::npos) << parseErrorOf(horizon);

  std::string odd_embedding = bytes;
  poke<std::int64_t>(odd_embedding, kLayout.hyper + 32, 5);
  reseal(odd_embedding);
  EXPECT_NE(parseErrorOf(odd_embedding).find("hyper-parameters"), std::string::npos);

  std::string nan_param = bytes;
  poke<float>(nan_param, kLayout.params + 4 * 3, std::numeric_limits<float>::quiet_NaN());
  reseal(nan_param);
  EXPECT_NE(parseErrorOf(nan_param).find("parameters.values"), std::string::npos);

  std::string bad_scale = bytes;
  poke<double>(bad_scale, kLayout.scale, -1.0);
  reseal(bad_scale);
  EXPECT_NE(parseErrorOf(bad_scale).find("normaliser"), std::string::npos);

  std::string bad_beta = bytes;
  poke<double>(bad_beta, kLayout.betas + 8, 1.5);
  reseal(bad_beta);
  EXPECT_NE(parseErrorOf(bad_beta).find("schedule.betas"), std::string::npos);

  std::string trailing = bytes + "x";
  EXPECT_NE(parseErrorOf(trailing).find("after the checksum"), std::string::npos);
}

TEST(PolicyFile, HostileSizesAreRejectedBeforeAllocating) {
  const std::string bytes = dse::encodePolicy(makePolicy<float>());
  const auto expectRejected = [&](auto edit, const char* field) {
    std::string hostile = bytes;
    edit(hostile);
    reseal(hostile);
    const std::string what = parseErrorOf(hostile);
    EXPECT_NE(what.find(field), std::string::npos) << what;
  };
  expectRejected([](std::string& b) { poke<std::uint32_t>(b, kLayout.tag_length, 0xFFFFFFFFu); }, "tag length");
  expectRejected([](std::string& b) { poke<std::uint32_t>(b, kLayout.hyper_count, 1u << 30); },
                 "hyper-parameter count");
  expectRejected([](std::string& b) { poke<std::int64_t>(b, kLayout.normaliser_dim, std::int64_t{1} << 61); },
                 "normaliser.dimension");
  expectRejected([](std::string& b) { poke<std::int64_t>(b, kLayout.normaliser_dim, -3); }, "normaliser.dimension");
  expectRejected([](std::string& b) { poke<std::int64_t>(b, kLayout.schedule_steps, std::int64_t{1} << 62); },
                 "schedule.steps");
  expectRejected(
      [](std::string& b) { poke<std::int64_t>(b, kLayout.param_count, std::numeric_limits<std::int64_t>::max()); },
      "parameters.count");
  expectRejected([](std::string& b) { poke<std::int64_t>(b, kLayout.hyper + 16, std::int64_t{1} << 40); },  // width
                 "hyper-parameters");
  expectRejected([](std::string& b) { poke<std::int64_t>(b, kLayout.dof, std::int64_t{1} << 50); }, "shapes.dof");
  expectRejected([](std::string& b) { poke<std::uint32_t>(b, kLayout.scalar_size, 16); }, "scalar size");
}

TEST(PolicyFile, FineTuneFromALoadedModel) {
  const std::string bytes = dse::encodePolicy(makePolicy<float>(9));
  const auto loaded = dse::decodePolicy<MlpDenoiser<float>>(bytes);
  Rng rng(3);
  Batch<double> trajectories(40, 6), observations(40, 2);
  for (Index i = 0; i < trajectories.size(); ++i) trajectories.data()[i] = rng.uniform(-1, 1);
  observations = trajectories.leftCols(2);
  MlpDenoiser<float> model(loaded.model().architecture());
  dse::DdpmTrainerOptions options;
  options.steps = 20;
  options.batch_size = 32;
  dse::DdpmTrainer trainer(model, loaded.schedule(), trajectories, observations, options);
  trainer.startFrom(loaded.model());
  EXPECT_EQ(model.parameters(), loaded.model().parameters());
  const dse::TrainingSummary summary = trainer.train();
  EXPECT_EQ(summary.steps, 20);
  EXPECT_TRUE(std::isfinite(summary.final_loss));
  EXPECT_GT((model.parameters() - loaded.model().parameters()).cwiseAbs().maxCoeff(), 0.0f);
  const DiffusionPolicy<MlpDenoiser<float>> tuned(model, loaded.schedule(), loaded.normalizer(), 3, 2);
  EXPECT_EQ(dse::decodePolicy<MlpDenoiser<float>>(dse::encodePolicy(tuned)).model().parameters(), model.parameters());
}

}  // namespace
