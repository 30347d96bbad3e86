#pragma once
// The policy file: a DiffusionPolicy<M> (dse/models/diffusion_policy.hpp) as versioned
// little-endian binary. A policy with a schedule of its own type is saved by its betas (custom) and
// loads back with a BetaSchedule of the same betas.
//
// Format version 2. Integers are little-endian two's complement, floats IEEE-754 little-endian:
//
//   section       field                   type         value
//   header        magic                   8 bytes      89 44 53 45 50 4F 4C 0A  ("\x89" "DSEPOL\n")
//                 format version          u32          2 (1 is read too: it has no basis section
//                                                      and means the identity basis)
//   architecture  tag length n            u32          1 .. 64
//                 tag                     n bytes      M::kArchitectureTag, e.g. "mlp"
//                 hyper-parameter count h u32          0 .. 64
//                 hyper-parameters        h x i64      M::Architecture::hyperParameters(), e.g. for
//                                                      "mlp": action_dim, observation_dim, width,
//                                                      depth, time_embedding
//                 scalar size             u32          4 (float32) or 8 (float64)
//   shapes        horizon, dof, obs dim   3 x i64
//   normaliser    kind                    u32          0 identity, 1 min-max, 2 gaussian
//                 dimension d             i64          = dof
//                 shift, then scale       2d x f64
//   basis         kind                    u32          0 identity, 1 dct, 2 bspline (version >= 2)
//                 coefficients K          i64          per joint; = horizon for the identity
//                 standardisation kind    u32          as the normaliser's
//                 dimension s             i64          0 (none) or K * dof
//                 shift, then scale       2s x f64
//   schedule      kind                    u32          0 linear, 1 cosine, 2 custom
//                 steps T                 i64          >= 1
//                 betas                   T x f64
//   parameters    count P                 i64          = the architecture's numParameters()
//                 values                  P x scalar   M::parameters(), in order
//   checksum      CRC-32                  u32          of every byte before it (dse/io/crc32.hpp)
//
// The magic's non-ASCII first byte and trailing newline expose text-mode transfers. Loading reads
// the whole file, checks magic and version, then walks the layout with every count bounded by the
// bytes that remain, so a hostile header cannot cause a large allocation; it requires the file to
// end right after the checksum and the checksum to match, and only then validates the values
// against the requested model type M (tag, scalar size, hyper-parameters, sizes, finiteness).
// Every failure is a dse::ParseError naming the file and the field; IoError if the file cannot be
// read or written. Saving is atomic (dse::writeFileAtomically). All functions are thread-safe.

#include <concepts>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <variant>
#include <vector>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/data/normalizer.hpp"
#include "dse/diffusion/noise_schedule.hpp"
#include "dse/error.hpp"
#include "dse/io/atomic_file.hpp"
#include "dse/io/crc32.hpp"
#include "dse/io/little_endian.hpp"
#include "dse/io/read_file.hpp"
#include "dse/models/diffusion_policy.hpp"
#include "dse/persistence/persistent_model.hpp"
#include "dse/persistence/policy_file_sections.hpp"
#include "dse/training/trainable_model.hpp"

namespace dse {

namespace detail {

// A BetaSchedule's construction; any other schedule is stored by its betas as custom.
template <NoiseSchedule S>
std::uint32_t scheduleKindCode(const S& schedule) {
  if constexpr (std::same_as<S, BetaSchedule>) {
    switch (schedule.kind()) {
      case BetaSchedule::Kind::kLinear:
        return 0;
      case BetaSchedule::Kind::kCosine:
        return 1;
      case BetaSchedule::Kind::kCustom:
        return 2;
    }
  }
  return 2;
}

}  // namespace detail

// The bytes of `policy` in the format above. InvalidArgument if the model reports more
// hyper-parameters than the format holds.
template <PersistentModel M, NoiseSchedule S>
[[nodiscard]] std::string encodePolicy(const DiffusionPolicy<M, S>& policy) {
  using Scalar = typename M::Scalar;
  static_assert(!M::kArchitectureTag.empty() && M::kArchitectureTag.size() <= detail::kMaxPolicyTagLength,
                "encodePolicy: the architecture tag must have 1 to 64 characters");
  const M& model = policy.model();
  const std::string_view tag = M::kArchitectureTag;
  const std::vector<std::int64_t> hyper = model.architecture().hyperParameters();
  if (hyper.size() > detail::kMaxPolicyHyperParameters)
    throw InvalidArgument(formatMessage("encodePolicy: ", hyper.size(), " hyper-parameters, the format holds ",
                                        detail::kMaxPolicyHyperParameters));
  const Normalizer& normalizer = policy.normalizer();
  std::vector<double> betas(static_cast<std::size_t>(policy.numTrainSteps()));
  for (int t = 0; t < policy.numTrainSteps(); ++t) betas[static_cast<std::size_t>(t)] = policy.schedule().beta(t);
  const Vector<Scalar>& params = model.parameters();

  std::string out;
  out.reserve(128 + tag.size() + 8 * hyper.size() + 16 * static_cast<std::size_t>(normalizer.dim()) + 8 * betas.size() +
              sizeof(Scalar) * static_cast<std::size_t>(params.size()));
  out.append(detail::kPolicyMagic);
  appendLittleEndian<std::uint32_t>(out, kPolicyFormatVersion);
  appendLittleEndian<std::uint32_t>(out, static_cast<std::uint32_t>(tag.size()));
  out.append(tag);
  appendLittleEndian<std::uint32_t>(out, static_cast<std::uint32_t>(hyper.size()));
  for (const std::int64_t h : hyper) appendLittleEndian<std::int64_t>(out, h);
  appendLittleEndian<std::uint32_t>(out, sizeof(Scalar));
  appendLittleEndian<std::int64_t>(out, policy.horizon());
  appendLittleEndian<std::int64_t>(out, policy.dof());
  appendLittleEndian<std::int64_t>(out, policy.observationDim());
  appendLittleEndian<std::uint32_t>(out, static_cast<std::uint32_t>(normalizer.kind()));
  appendLittleEndian<std::int64_t>(out, normalizer.dim());
  for (Index i = 0; i < normalizer.dim(); ++i) appendLittleEndian<double>(out, normalizer.shift()[i]);
  for (Index i = 0; i < normalizer.dim(); ++i) appendLittleEndian<double>(out, normalizer.scale()[i]);
  appendLittleEndian<std::uint32_t>(out, static_cast<std::uint32_t>(policy.basis().kind()));
  appendLittleEndian<std::int64_t>(out, policy.basis().numCoefficients());
  const Normalizer& standard = policy.basis().standardization();
  appendLittleEndian<std::uint32_t>(out, static_cast<std::uint32_t>(standard.kind()));
  appendLittleEndian<std::int64_t>(out, standard.dim());
  for (Index i = 0; i < standard.dim(); ++i) appendLittleEndian<double>(out, standard.shift()[i]);
  for (Index i = 0; i < standard.dim(); ++i) appendLittleEndian<double>(out, standard.scale()[i]);
  appendLittleEndian<std::uint32_t>(out, detail::scheduleKindCode(policy.schedule()));
  appendLittleEndian<std::int64_t>(out, static_cast<std::int64_t>(betas.size()));
  for (const double b : betas) appendLittleEndian<double>(out, b);
  appendLittleEndian<std::int64_t>(out, params.size());
  for (Index i = 0; i < params.size(); ++i) appendLittleEndian<Scalar>(out, params[i]);
  appendLittleEndian<std::uint32_t>(out, crc32(out));
  return out;
}

// The architecture tag of the policy in `bytes` (e.g. "mlp"), read from its header only: which
// model type decodes it. ParseError for a file that is not a policy file of a known version.
[[nodiscard]] inline std::string policyArchitectureTag(std::string_view bytes, std::string_view source = "<memory>") {
  ByteReader in(bytes, source);
  return std::string(detail::readPolicyHeader(in, source).tag);
}

// The policy in `bytes`; `source` names them in errors (the file name). ParseError as described in
// the header comment: the sections are read in order, the checksum checked, then their values
// validated against model type M and built.
template <PersistentModel M>
[[nodiscard]] DiffusionPolicy<M> decodePolicy(std::string_view bytes, std::string_view source = "<memory>") {
  using Scalar = typename M::Scalar;
  using Architecture = typename M::Architecture;
  const detail::PolicyFieldErrors fail{source};
  ByteReader in(bytes, source);
  const auto [version, tag] = detail::readPolicyHeader(in, source);
  const detail::PolicyArchitectureSection arch = detail::readPolicyArchitecture(in, fail);
  const detail::PolicyShapesSection shapes = detail::readPolicyShapes(in);
  const detail::PolicyNormalizerSection normalizer = detail::readPolicyNormalizer(in, fail);
  const detail::PolicyBasisSection basis = detail::readPolicyBasis(in, fail, version, shapes.horizon);
  const detail::PolicyScheduleSection schedule = detail::readPolicySchedule(in, fail);
  const detail::PolicyParametersSection params = detail::readPolicyParameters(in, fail, arch.scalar_size);
  detail::readPolicyChecksum(in, bytes, fail);

  // The bytes are as written; now they must describe a policy of model type M.
  if (tag != M::kArchitectureTag)
    throw fail("architecture.tag", "'", tag, "', but the requested model type is '", M::kArchitectureTag, "'");
  if (arch.scalar_size != sizeof(Scalar))
    throw fail("architecture.scalar size", arch.scalar_size, " bytes, but the requested model has ", sizeof(Scalar),
               "-byte scalars (load it with the other scalar type and cast())");
  const Architecture architecture = fail.build(
      "architecture.hyper-parameters", [&] { return Architecture::fromHyperParameters(arch.hyper_parameters); });
  detail::checkPolicySections(shapes, normalizer, basis, schedule, fail);
  const Index expected_params = architecture.numParameters();
  if (static_cast<Index>(params.count) != expected_params)
    throw fail("parameters.count", params.count, ", but the architecture has ", expected_params, " parameters");
  // The model (its parameters fit in the file) fixes the coefficients x dof, which bound the basis
  // built below: the basis is H x K, and the horizon alone is not bounded by the bytes.
  M model(architecture);
  if (model.actionDim() != basis.coefficients * shapes.dof || model.observationDim() != shapes.obs_dim)
    throw fail("shapes", "basis coefficients ", basis.coefficients, " x dof ", shapes.dof, " and observation dim ",
               shapes.obs_dim, " do not match the architecture's actionDim ", model.actionDim(), " and observationDim ",
               model.observationDim());

  Normalizer decoded_normalizer = detail::decodePolicyNormalizer(normalizer, fail);
  BetaSchedule decoded_schedule = detail::decodePolicySchedule(schedule, fail);
  TemporalBasis decoded_basis = detail::decodePolicyBasis(basis, shapes.horizon, fail);
  fail.build("parameters.values", [&] {
    model.setParameters(detail::decodePolicyParameters<Scalar>(params));
    return 0;
  });
  return fail.build("shapes", [&] {
    return DiffusionPolicy<M>(std::move(model), std::move(decoded_schedule), std::move(decoded_normalizer),
                              static_cast<Index>(shapes.horizon), static_cast<Index>(shapes.dof),
                              std::move(decoded_basis));
  });
}

// Writes `policy` to `path` atomically. IoError if the file cannot be written.
template <PersistentModel M, NoiseSchedule S>
void savePolicy(const DiffusionPolicy<M, S>& policy, const std::filesystem::path& path) {
  writeFileAtomically(path, encodePolicy(policy));
}

// The policy in `bytes` as whichever of the model types Ms its architecture tag names. ParseError
// for a tag none of them has, or as decodePolicy.
template <PersistentModel... Ms>
requires(sizeof...(Ms) >= 1)
    [[nodiscard]] std::variant<DiffusionPolicy<Ms>...> decodePolicyOf(std::string_view bytes,
                                                                      std::string_view source = "<memory>") {
  const std::string tag = policyArchitectureTag(bytes, source);
  std::optional<std::variant<DiffusionPolicy<Ms>...>> out;
  ((tag == Ms::kArchitectureTag && !out ? (void)out.emplace(decodePolicy<Ms>(bytes, source)) : void()), ...);
  if (!out) {
    std::string known;
    ((known += (known.empty() ? "'" : ", '") + std::string(Ms::kArchitectureTag) + "'"), ...);
    throw ParseError(
        formatMessage(source, ": field 'architecture.tag': '", tag, "' is not one of the model types ", known));
  }
  return std::move(*out);
}

// Reads the policy at `path` as model type M. IoError if it cannot be read, ParseError otherwise.
template <PersistentModel M>
[[nodiscard]] DiffusionPolicy<M> loadPolicy(const std::filesystem::path& path) {
  return decodePolicy<M>(readFile(path), path.string());
}

}  // namespace dse
