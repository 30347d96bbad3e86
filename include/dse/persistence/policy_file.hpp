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
#include <cstdio>
#include <filesystem>
#include <limits>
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
#include "dse/training/trainable_model.hpp"

namespace dse {

// A model the policy file can hold: a TrainableModel in float or double whose architecture
// round-trips through a list of integers and is enough to construct the model.
template <class M>
concept PersistentModel = TrainableModel<M> &&
    (std::same_as<typename M::Scalar, float> || std::same_as<typename M::Scalar, double>)&&std::constructible_from<
        M, const typename M::Architecture&>&& requires(const typename M::Architecture& a,
                                                       std::span<const std::int64_t> values) {
  { M::kArchitectureTag } -> std::convertible_to<std::string_view>;
  { a.hyperParameters() } -> std::convertible_to<std::vector<std::int64_t>>;
  { M::Architecture::fromHyperParameters(values) } -> std::convertible_to<typename M::Architecture>;
  { a.numParameters() } -> std::convertible_to<Index>;
};

inline constexpr std::uint32_t kPolicyFormatVersion = 2;

namespace detail {

inline constexpr std::string_view kPolicyMagic{
    "\x89"
    "DSEPOL\n",
    8};
inline constexpr std::uint32_t kMaxPolicyTagLength = 64;
inline constexpr std::uint32_t kMaxPolicyHyperParameters = 64;
// Sizes past 2^31 would overflow the products the format implies; no real policy comes near.
inline constexpr std::int64_t kMaxPolicyExtent = std::int64_t{1} << 31;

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

inline std::string hex32(std::uint32_t value) {
  char buffer[16];
  std::snprintf(buffer, sizeof buffer, "0x%08X", static_cast<unsigned>(value));
  return buffer;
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

// The policy in `bytes`; `source` names them in errors (the file name). ParseError as described in
// the header comment.
namespace detail {

struct PolicyHeader {
  std::uint32_t version;
  std::string_view tag;  // the architecture tag, a view into the bytes
};

// Magic, format version and architecture tag: what every policy file starts with.
inline PolicyHeader readPolicyHeader(ByteReader& in, std::string_view source) {
  const auto fail = [&](std::string_view field, const auto&... what) {
    return ParseError(formatMessage(source, ": field '", field, "': ", what...));
  };
  if (in.take(kPolicyMagic.size(), "field 'magic'") != kPolicyMagic)
    throw ParseError(formatMessage(source, ": not a dse policy file (the magic bytes differ)"));
  const auto version = in.read<std::uint32_t>("field 'format version'");
  if (version < 1 || version > kPolicyFormatVersion)
    throw fail("format version", version,
               version > kPolicyFormatVersion ? " is newer than this build of dse reads (" : " is unknown (expected ",
               "1 .. ", kPolicyFormatVersion, ")");
  const auto tag_length = in.read<std::uint32_t>("field 'architecture.tag length'");
  if (tag_length < 1 || tag_length > kMaxPolicyTagLength)
    throw fail("architecture.tag length", tag_length, " is outside [1, ", kMaxPolicyTagLength, "]");
  return {version, in.take(tag_length, "field 'architecture.tag'")};
}

}  // namespace detail

// The architecture tag of the policy in `bytes` (e.g. "mlp"), read from its header only: which
// model type decodes it. ParseError for a file that is not a policy file of a known version.
[[nodiscard]] inline std::string policyArchitectureTag(std::string_view bytes, std::string_view source = "<memory>") {
  ByteReader in(bytes, source);
  return std::string(detail::readPolicyHeader(in, source).tag);
}

template <PersistentModel M>
[[nodiscard]] DiffusionPolicy<M> decodePolicy(std::string_view bytes, std::string_view source = "<memory>") {
  using Scalar = typename M::Scalar;
  using Architecture = typename M::Architecture;
  const auto fail = [&](std::string_view field, const auto&... what) {
    return ParseError(formatMessage(source, ": field '", field, "': ", what...));
  };
  // A count of `unit`-byte items that must fit in what remains of the file.
  const auto count = [&](ByteReader& in, std::string_view field, std::int64_t n, std::size_t unit) {
    if (n < 0 || static_cast<std::uint64_t>(n) > in.remaining() / unit)
      throw fail(field, n, " items of ", unit, " bytes do not fit in the ", in.remaining(),
                 " bytes that remain (truncated or corrupt)");
    return static_cast<std::size_t>(n);
  };

  ByteReader in(bytes, source);
  const auto [version, tag] = detail::readPolicyHeader(in, source);
  const auto num_hyper = in.read<std::uint32_t>("field 'architecture.hyper-parameter count'");
  if (num_hyper > detail::kMaxPolicyHyperParameters)
    throw fail("architecture.hyper-parameter count", num_hyper, " exceeds ", detail::kMaxPolicyHyperParameters);
  std::vector<std::int64_t> hyper(num_hyper);
  for (auto& h : hyper) h = in.read<std::int64_t>("field 'architecture.hyper-parameters'");
  const auto scalar_size = in.read<std::uint32_t>("field 'architecture.scalar size'");
  if (scalar_size != 4 && scalar_size != 8) throw fail("architecture.scalar size", scalar_size, " is neither 4 nor 8");

  const auto horizon = in.read<std::int64_t>("field 'shapes.horizon'");
  const auto dof = in.read<std::int64_t>("field 'shapes.dof'");
  const auto obs_dim = in.read<std::int64_t>("field 'shapes.observation dim'");

  const auto normalizer_kind = in.read<std::uint32_t>("field 'normaliser.kind'");
  const std::size_t dim = count(in, "normaliser.dimension", in.read<std::int64_t>("field 'normaliser.dimension'"), 16);
  const std::string_view shift_bytes = in.take(8 * dim, "field 'normaliser.shift'");
  const std::string_view scale_bytes = in.take(8 * dim, "field 'normaliser.scale'");
  std::uint32_t basis_kind = 0, standard_kind = 0;
  std::int64_t coefficients = horizon;
  std::size_t standard_dim = 0;
  std::string_view standard_shift, standard_scale;
  if (version >= 2) {
    basis_kind = in.read<std::uint32_t>("field 'basis.kind'");
    coefficients = in.read<std::int64_t>("field 'basis.coefficients'");
    standard_kind = in.read<std::uint32_t>("field 'basis.standardisation kind'");
    standard_dim = count(in, "basis.standardisation dimension",
                         in.read<std::int64_t>("field 'basis.standardisation dimension'"), 16);
    standard_shift = in.take(8 * standard_dim, "field 'basis.standardisation shift'");
    standard_scale = in.take(8 * standard_dim, "field 'basis.standardisation scale'");
  }

  const auto schedule_kind = in.read<std::uint32_t>("field 'schedule.kind'");
  const std::size_t steps = count(in, "schedule.steps", in.read<std::int64_t>("field 'schedule.steps'"), 8);
  const std::string_view beta_bytes = in.take(8 * steps, "field 'schedule.betas'");

  const std::size_t num_params =
      count(in, "parameters.count", in.read<std::int64_t>("field 'parameters.count'"), scalar_size);
  const std::string_view param_bytes = in.take(scalar_size * num_params, "field 'parameters.values'");

  const std::size_t checked = in.offset();
  const auto stored_crc = in.read<std::uint32_t>("field 'checksum'");
  if (in.remaining() != 0)
    throw ParseError(formatMessage(source, ": ", in.remaining(), " unexpected bytes after the checksum"));
  const std::uint32_t actual_crc = crc32(bytes.substr(0, checked));
  if (actual_crc != stored_crc)
    throw fail("checksum", "stored ", detail::hex32(stored_crc), ", computed ", detail::hex32(actual_crc),
               ": the file is corrupt");

  // The bytes are as written; now they must describe a policy of model type M.
  if (tag != M::kArchitectureTag)
    throw fail("architecture.tag", "'", tag, "', but the requested model type is '", M::kArchitectureTag, "'");
  if (scalar_size != sizeof(Scalar))
    throw fail("architecture.scalar size", scalar_size, " bytes, but the requested model has ", sizeof(Scalar),
               "-byte scalars (load it with the other scalar type and cast())");
  // Runs make(), turning an InvalidArgument of the value it builds into a ParseError for `field`.
  const auto build = [&](std::string_view field, auto&& make) {
    try {
      return make();
    } catch (const InvalidArgument& e) {
      throw fail(field, e.what());
    }
  };
  const Architecture architecture =
      build("architecture.hyper-parameters", [&] { return Architecture::fromHyperParameters(hyper); });
  const auto extent = [&](std::string_view field, std::int64_t value, std::int64_t lo) {
    if (value < lo || value > detail::kMaxPolicyExtent)
      throw fail(field, value, " is outside [", lo, ", ", detail::kMaxPolicyExtent, "]");
  };
  extent("shapes.horizon", horizon, 1);
  extent("shapes.dof", dof, 1);
  extent("shapes.observation dim", obs_dim, 0);
  if (normalizer_kind > 2) throw fail("normaliser.kind", normalizer_kind, " is not 0, 1 or 2");
  if (static_cast<std::int64_t>(dim) != dof) throw fail("normaliser.dimension", dim, ", but dof is ", dof);
  if (basis_kind > 2) throw fail("basis.kind", basis_kind, " is not 0, 1 or 2");
  extent("basis.coefficients", coefficients, 1);
  if (standard_kind > 2) throw fail("basis.standardisation kind", standard_kind, " is not 0, 1 or 2");
  if (standard_dim != 0 && static_cast<std::int64_t>(standard_dim) != coefficients * dof)
    throw fail("basis.standardisation dimension", standard_dim, ", but coefficients x dof is ", coefficients * dof);
  if (schedule_kind > 2) throw fail("schedule.kind", schedule_kind, " is not 0, 1 or 2");
  if (steps < 1 || steps > static_cast<std::size_t>(std::numeric_limits<int>::max()))
    throw fail("schedule.steps", steps, " is outside [1, ", std::numeric_limits<int>::max(), "]");
  const Index expected_params = architecture.numParameters();
  if (static_cast<Index>(num_params) != expected_params)
    throw fail("parameters.count", num_params, ", but the architecture has ", expected_params, " parameters");
  // The model (its parameters fit in the file) fixes the coefficients x dof, which bound the basis
  // built below: the basis is H x K, and the horizon alone is not bounded by the bytes.
  M model(architecture);
  if (model.actionDim() != coefficients * dof || model.observationDim() != obs_dim)
    throw fail("shapes", "basis coefficients ", coefficients, " x dof ", dof, " and observation dim ", obs_dim,
               " do not match the architecture's actionDim ", model.actionDim(), " and observationDim ",
               model.observationDim());

  Eigen::VectorXd shift(static_cast<Index>(dim)), scale(static_cast<Index>(dim));
  for (std::size_t i = 0; i < dim; ++i) {
    shift[static_cast<Index>(i)] = loadLittleEndian<double>(shift_bytes.data() + 8 * i);
    scale[static_cast<Index>(i)] = loadLittleEndian<double>(scale_bytes.data() + 8 * i);
  }
  std::vector<double> betas(steps);
  for (std::size_t t = 0; t < steps; ++t) betas[t] = loadLittleEndian<double>(beta_bytes.data() + 8 * t);
  Vector<Scalar> params(static_cast<Index>(num_params));
  for (std::size_t i = 0; i < num_params; ++i)
    params[static_cast<Index>(i)] = loadLittleEndian<Scalar>(param_bytes.data() + sizeof(Scalar) * i);

  constexpr BetaSchedule::Kind kScheduleKinds[] = {BetaSchedule::Kind::kLinear, BetaSchedule::Kind::kCosine,
                                                   BetaSchedule::Kind::kCustom};
  Normalizer normalizer = build("normaliser", [&] {
    return Normalizer(static_cast<Normalizer::Kind>(normalizer_kind), std::move(shift), std::move(scale));
  });
  BetaSchedule schedule =
      build("schedule.betas", [&] { return BetaSchedule(std::move(betas), kScheduleKinds[schedule_kind]); });
  const auto vectorAt = [](std::string_view bytes, std::size_t n) {
    Eigen::VectorXd v(static_cast<Index>(n));
    for (std::size_t i = 0; i < n; ++i) v[static_cast<Index>(i)] = loadLittleEndian<double>(bytes.data() + 8 * i);
    return v;
  };
  TemporalBasis basis = build("basis", [&] {
    return TemporalBasis::make(static_cast<TemporalBasis::Kind>(basis_kind), static_cast<Index>(horizon),
                               static_cast<Index>(coefficients));
  });
  if (standard_dim > 0)
    basis = build("basis.standardisation", [&] {
      return basis.withStandardization(Normalizer(static_cast<Normalizer::Kind>(standard_kind),
                                                  vectorAt(standard_shift, standard_dim),
                                                  vectorAt(standard_scale, standard_dim)));
    });
  build("parameters.values", [&] {
    model.setParameters(params);
    return 0;
  });
  return build("shapes", [&] {
    return DiffusionPolicy<M>(std::move(model), std::move(schedule), std::move(normalizer), static_cast<Index>(horizon),
                              static_cast<Index>(dof), std::move(basis));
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
