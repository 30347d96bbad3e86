#pragma once
// What the property suites of dse/testing share: a call that throws is a failed property (not a
// crashed test), numbers printed to round-trip, and the real part and epsilon of a scalar that may
// be a ceres::Jet (detected without including Ceres).

#include <exception>
#include <limits>
#include <sstream>
#include <string>
#include <type_traits>
#include <utility>

#include <gtest/gtest.h>

namespace dse::testing::detail {

// A ceres::Jet: anything with a real part .a and a dual part .v.
template <class S>
concept JetLike = requires(const S& s) {
  s.a;
  s.v;
};

template <class S>
struct Real {
  using type = S;
};
template <JetLike S>
struct Real<S> {
  using type = std::remove_cvref_t<decltype(std::declval<S>().a)>;
};

template <class S>
double real(const S& s) {
  if constexpr (JetLike<S>)
    return static_cast<double>(s.a);
  else
    return static_cast<double>(s);
}

// The machine epsilon of S's real type.
template <class S>
double epsilon() {
  return static_cast<double>(std::numeric_limits<typename Real<S>::type>::epsilon());
}

inline std::string number(double x) {
  std::ostringstream out;
  out.precision(17);
  out << x;
  return out.str();
}

// f() as the property's result; an exception from the type under test is a failure naming `what`.
template <class F>
::testing::AssertionResult guarded(const char* what, F&& f) {
  try {
    return std::forward<F>(f)();
  } catch (const std::exception& e) {
    return ::testing::AssertionFailure() << what << ": threw " << e.what();
  }
}

}  // namespace dse::testing::detail
