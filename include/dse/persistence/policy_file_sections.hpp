#pragma once
// The layout of the policy file (dse/persistence/policy_file.hpp) as decodePolicy reads it, one
// section at a time: the format's constants, the reader of each section (every count bounded by
// the bytes that remain, arrays kept as views into the bytes), the checks of their values that need
// no model type, and the values they decode to: one function per section, so that its fields,
// bounds and messages read in one place. Every failure is a dse::ParseError naming the file and the
// field. Thread-safe: pure functions.

#include <cstdint>
#include <cstdio>
#include <limits>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/data/normalizer.hpp"
#include "dse/data/temporal_basis.hpp"
#include "dse/diffusion/noise_schedule.hpp"
#include "dse/error.hpp"
#include "dse/io/crc32.hpp"
#include "dse/io/little_endian.hpp"

namespace dse {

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

inline std::string hex32(std::uint32_t value) {
  char buffer[16];
  std::snprintf(buffer, sizeof buffer, "0x%08X", static_cast<unsigned>(value));
  return buffer;
}

// The errors of the policy file `source`, each a ParseError naming the file and the field.
struct PolicyFieldErrors {
  std::string_view source;

  template <class... What>
  [[nodiscard]] ParseError operator()(std::string_view field, const What&... what) const {
    return ParseError(formatMessage(source, ": field '", field, "': ", what...));
  }
  // A count of `unit`-byte items that must fit in what remains of the file.
  [[nodiscard]] std::size_t count(const ByteReader& in, std::string_view field, std::int64_t n,
                                  std::size_t unit) const {
    if (n < 0 || static_cast<std::uint64_t>(n) > in.remaining() / unit)
      throw operator()(field, n, " items of ", unit, " bytes do not fit in the ", in.remaining(),
                       " bytes that remain (truncated or corrupt)");
    return static_cast<std::size_t>(n);
  }
  // Runs make(), turning an InvalidArgument of the value it builds into a ParseError for `field`.
  template <class Make>
  auto build(std::string_view field, Make&& make) const {
    try {
      return make();
    } catch (const InvalidArgument& e) {
      throw operator()(field, e.what());
    }
  }
  // An extent of the file in [lo, kMaxPolicyExtent].
  void checkExtent(std::string_view field, std::int64_t value, std::int64_t lo) const {
    if (value < lo || value > kMaxPolicyExtent)
      throw operator()(field, value, " is outside [", lo, ", ", kMaxPolicyExtent, "]");
  }
};

struct PolicyHeader {
  std::uint32_t version;
  std::string_view tag;  // the architecture tag, a view into the bytes
};

// Magic, format version and architecture tag: what every policy file starts with.
inline PolicyHeader readPolicyHeader(ByteReader& in, std::string_view source) {
  const PolicyFieldErrors fail{source};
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

// The sections after the header, as read: every count bounded by the bytes that remain, arrays as
// views into the bytes. decodePolicy validates their values only once the checksum matched.
struct PolicyArchitectureSection {
  std::vector<std::int64_t> hyper_parameters;
  std::uint32_t scalar_size;
};
struct PolicyShapesSection {
  std::int64_t horizon, dof, obs_dim;
};
struct PolicyNormalizerSection {
  std::uint32_t kind;
  std::size_t dim;
  std::string_view shift, scale;
};
struct PolicyBasisSection {
  std::uint32_t kind = 0;
  std::int64_t coefficients = 0;
  std::uint32_t standard_kind = 0;
  std::size_t standard_dim = 0;
  std::string_view standard_shift, standard_scale;
};
struct PolicyScheduleSection {
  std::uint32_t kind;
  std::size_t steps;
  std::string_view betas;
};
struct PolicyParametersSection {
  std::size_t count;
  std::string_view values;
};

inline PolicyArchitectureSection readPolicyArchitecture(ByteReader& in, const PolicyFieldErrors& fail) {
  const auto num_hyper = in.read<std::uint32_t>("field 'architecture.hyper-parameter count'");
  if (num_hyper > kMaxPolicyHyperParameters)
    throw fail("architecture.hyper-parameter count", num_hyper, " exceeds ", kMaxPolicyHyperParameters);
  std::vector<std::int64_t> hyper(num_hyper);
  for (auto& h : hyper) h = in.read<std::int64_t>("field 'architecture.hyper-parameters'");
  const auto scalar_size = in.read<std::uint32_t>("field 'architecture.scalar size'");
  if (scalar_size != 4 && scalar_size != 8) throw fail("architecture.scalar size", scalar_size, " is neither 4 nor 8");
  return {std::move(hyper), scalar_size};
}

inline PolicyShapesSection readPolicyShapes(ByteReader& in) {
  const auto horizon = in.read<std::int64_t>("field 'shapes.horizon'");
  const auto dof = in.read<std::int64_t>("field 'shapes.dof'");
  const auto obs_dim = in.read<std::int64_t>("field 'shapes.observation dim'");
  return {horizon, dof, obs_dim};
}

inline PolicyNormalizerSection readPolicyNormalizer(ByteReader& in, const PolicyFieldErrors& fail) {
  const auto kind = in.read<std::uint32_t>("field 'normaliser.kind'");
  const std::size_t dim =
      fail.count(in, "normaliser.dimension", in.read<std::int64_t>("field 'normaliser.dimension'"), 16);
  const std::string_view shift = in.take(8 * dim, "field 'normaliser.shift'");
  const std::string_view scale = in.take(8 * dim, "field 'normaliser.scale'");
  return {kind, dim, shift, scale};
}

// Version 1 has no basis section: the identity basis, `horizon` coefficients.
inline PolicyBasisSection readPolicyBasis(ByteReader& in, const PolicyFieldErrors& fail, std::uint32_t version,
                                          std::int64_t horizon) {
  PolicyBasisSection b;
  b.coefficients = horizon;
  if (version >= 2) {
    b.kind = in.read<std::uint32_t>("field 'basis.kind'");
    b.coefficients = in.read<std::int64_t>("field 'basis.coefficients'");
    b.standard_kind = in.read<std::uint32_t>("field 'basis.standardisation kind'");
    b.standard_dim = fail.count(in, "basis.standardisation dimension",
                                in.read<std::int64_t>("field 'basis.standardisation dimension'"), 16);
    b.standard_shift = in.take(8 * b.standard_dim, "field 'basis.standardisation shift'");
    b.standard_scale = in.take(8 * b.standard_dim, "field 'basis.standardisation scale'");
  }
  return b;
}

inline PolicyScheduleSection readPolicySchedule(ByteReader& in, const PolicyFieldErrors& fail) {
  const auto kind = in.read<std::uint32_t>("field 'schedule.kind'");
  const std::size_t steps = fail.count(in, "schedule.steps", in.read<std::int64_t>("field 'schedule.steps'"), 8);
  return {kind, steps, in.take(8 * steps, "field 'schedule.betas'")};
}

inline PolicyParametersSection readPolicyParameters(ByteReader& in, const PolicyFieldErrors& fail,
                                                    std::uint32_t scalar_size) {
  const std::size_t count =
      fail.count(in, "parameters.count", in.read<std::int64_t>("field 'parameters.count'"), scalar_size);
  return {count, in.take(scalar_size * count, "field 'parameters.values'")};
}

// The CRC-32 of every byte of `bytes` before it, which must end the file.
inline void readPolicyChecksum(ByteReader& in, std::string_view bytes, const PolicyFieldErrors& fail) {
  const std::size_t checked = in.offset();
  const auto stored_crc = in.read<std::uint32_t>("field 'checksum'");
  if (in.remaining() != 0)
    throw ParseError(formatMessage(fail.source, ": ", in.remaining(), " unexpected bytes after the checksum"));
  const std::uint32_t actual_crc = crc32(bytes.substr(0, checked));
  if (actual_crc != stored_crc)
    throw fail("checksum", "stored ", hex32(stored_crc), ", computed ", hex32(actual_crc), ": the file is corrupt");
}

// The checks of the sections' values that need no model type, in the order of the file.
inline void checkPolicySections(const PolicyShapesSection& shapes, const PolicyNormalizerSection& normalizer,
                                const PolicyBasisSection& basis, const PolicyScheduleSection& schedule,
                                const PolicyFieldErrors& fail) {
  const std::int64_t dof = shapes.dof;
  fail.checkExtent("shapes.horizon", shapes.horizon, 1);
  fail.checkExtent("shapes.dof", dof, 1);
  fail.checkExtent("shapes.observation dim", shapes.obs_dim, 0);
  if (normalizer.kind > 2) throw fail("normaliser.kind", normalizer.kind, " is not 0, 1 or 2");
  if (static_cast<std::int64_t>(normalizer.dim) != dof)
    throw fail("normaliser.dimension", normalizer.dim, ", but dof is ", dof);
  if (basis.kind > 2) throw fail("basis.kind", basis.kind, " is not 0, 1 or 2");
  fail.checkExtent("basis.coefficients", basis.coefficients, 1);
  if (basis.standard_kind > 2) throw fail("basis.standardisation kind", basis.standard_kind, " is not 0, 1 or 2");
  if (basis.standard_dim != 0 && static_cast<std::int64_t>(basis.standard_dim) != basis.coefficients * dof)
    throw fail("basis.standardisation dimension", basis.standard_dim, ", but coefficients x dof is ",
               basis.coefficients * dof);
  if (schedule.kind > 2) throw fail("schedule.kind", schedule.kind, " is not 0, 1 or 2");
  if (schedule.steps < 1 || schedule.steps > static_cast<std::size_t>(std::numeric_limits<int>::max()))
    throw fail("schedule.steps", schedule.steps, " is outside [1, ", std::numeric_limits<int>::max(), "]");
}

// n little-endian f64 at `bytes`.
inline Eigen::VectorXd policyDoubles(std::string_view bytes, std::size_t n) {
  Eigen::VectorXd v(static_cast<Index>(n));
  for (std::size_t i = 0; i < n; ++i) v[static_cast<Index>(i)] = loadLittleEndian<double>(bytes.data() + 8 * i);
  return v;
}

// The values of the checked sections.
inline Normalizer decodePolicyNormalizer(const PolicyNormalizerSection& n, const PolicyFieldErrors& fail) {
  return fail.build("normaliser", [&] {
    return Normalizer(static_cast<Normalizer::Kind>(n.kind), policyDoubles(n.shift, n.dim),
                      policyDoubles(n.scale, n.dim));
  });
}

inline BetaSchedule decodePolicySchedule(const PolicyScheduleSection& s, const PolicyFieldErrors& fail) {
  std::vector<double> betas(s.steps);
  for (std::size_t t = 0; t < s.steps; ++t) betas[t] = loadLittleEndian<double>(s.betas.data() + 8 * t);
  constexpr BetaSchedule::Kind kScheduleKinds[] = {BetaSchedule::Kind::kLinear, BetaSchedule::Kind::kCosine,
                                                   BetaSchedule::Kind::kCustom};
  return fail.build("schedule.betas", [&] { return BetaSchedule(std::move(betas), kScheduleKinds[s.kind]); });
}

inline TemporalBasis decodePolicyBasis(const PolicyBasisSection& b, std::int64_t horizon,
                                       const PolicyFieldErrors& fail) {
  TemporalBasis basis = fail.build("basis", [&] {
    return TemporalBasis::make(static_cast<TemporalBasis::Kind>(b.kind), static_cast<Index>(horizon),
                               static_cast<Index>(b.coefficients));
  });
  if (b.standard_dim > 0)
    basis = fail.build("basis.standardisation", [&] {
      return basis.withStandardization(Normalizer(static_cast<Normalizer::Kind>(b.standard_kind),
                                                  policyDoubles(b.standard_shift, b.standard_dim),
                                                  policyDoubles(b.standard_scale, b.standard_dim)));
    });
  return basis;
}

template <class Scalar>
Vector<Scalar> decodePolicyParameters(const PolicyParametersSection& p) {
  Vector<Scalar> params(static_cast<Index>(p.count));
  for (std::size_t i = 0; i < p.count; ++i)
    params[static_cast<Index>(i)] = loadLittleEndian<Scalar>(p.values.data() + sizeof(Scalar) * i);
  return params;
}

}  // namespace detail

}  // namespace dse
