#pragma once
// The names Python uses for dse's enumerations (plain strings, listed in the type stubs as
// Literal types), and back. An unknown name is a dse::InvalidArgument listing the known ones.

#include <string>

#include "dse/core.hpp"

namespace dse_python {

inline dse::Normalizer::Kind normalizerKind(const std::string& name) {
  if (name == "identity") return dse::Normalizer::Kind::kIdentity;
  if (name == "minmax") return dse::Normalizer::Kind::kMinMax;
  if (name == "gaussian") return dse::Normalizer::Kind::kGaussian;
  throw dse::InvalidArgument(
      dse::formatMessage("normaliser kind '", name, "' is not one of 'identity', 'minmax', 'gaussian'"));
}

inline const char* normalizerKindName(dse::Normalizer::Kind kind) {
  switch (kind) {
    case dse::Normalizer::Kind::kIdentity:
      return "identity";
    case dse::Normalizer::Kind::kMinMax:
      return "minmax";
    case dse::Normalizer::Kind::kGaussian:
      return "gaussian";
  }
  return "?";
}

inline dse::TemporalBasis::Kind basisKind(const std::string& name) {
  if (name == "identity") return dse::TemporalBasis::Kind::kIdentity;
  if (name == "dct") return dse::TemporalBasis::Kind::kDct;
  if (name == "bspline") return dse::TemporalBasis::Kind::kBSpline;
  throw dse::InvalidArgument(dse::formatMessage("basis kind '", name, "' is not one of 'identity', 'dct', 'bspline'"));
}

inline const char* scheduleKindName(dse::BetaSchedule::Kind kind) {
  switch (kind) {
    case dse::BetaSchedule::Kind::kLinear:
      return "linear";
    case dse::BetaSchedule::Kind::kCosine:
      return "cosine";
    case dse::BetaSchedule::Kind::kCustom:
      return "custom";
  }
  return "?";
}

}  // namespace dse_python
