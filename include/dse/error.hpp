#pragma once
// Every error dse reports is an exception derived from dse::Error.
//
// Public entry points validate their arguments and throw one of the subtypes below with a message
// that names what was wrong: the file, the field and the offending value. Internal invariants use
// DSE_ASSERT (dse/assert.hpp) instead. No dse function reports failure through NaN, a null pointer
// or a silent clamp.

#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>

namespace dse {

class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// An argument has a value outside its documented domain (negative weight, steps > T, ...).
class InvalidArgument : public Error {
 public:
  using Error::Error;
};

// Sizes of arguments disagree (rows, columns, dof, number of weights, ...).
class DimensionMismatch : public InvalidArgument {
 public:
  using InvalidArgument::InvalidArgument;
};

// A file or string could not be read as the format it claims to be (URDF, .npy, CSV, model file).
class ParseError : public Error {
 public:
  using Error::Error;
};

// The operating system refused a read or write (missing file, permissions, full disk).
class IoError : public Error {
 public:
  using Error::Error;
};

// A computation produced a non-finite value or failed to converge where convergence is promised.
class NumericalError : public Error {
 public:
  using Error::Error;
};

// Streams every argument into one string, numbers with 17 significant digits (doubles
// round-trip): formatMessage("expected ", n, " rows, got ", m). For messages of dse::Error and of
// users' own errors alike.
template <class... Args>
[[nodiscard]] std::string formatMessage(Args&&... args) {
  std::ostringstream out;
  out.precision(17);
  (out << ... << std::forward<Args>(args));
  return out.str();
}

}  // namespace dse
