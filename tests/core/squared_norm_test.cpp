#include "dse/squared_norm.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <vector>

#include "dse/rng.hpp"

namespace {

using dse::Index;

// Against a sum in long double: every length around the 16 lanes and a training step's gradient;
// float entries (their squares are exact in double) and double ones.
template <class Scalar>
void checkAgainstLongDouble() {
  dse::Rng rng(4);
  for (const Index n : {0, 1, 7, 15, 16, 17, 31, 33, 1000, 264928}) {
    std::vector<Scalar> x(static_cast<std::size_t>(n));
    long double exact = 0.0L;
    for (Scalar& v : x) {
      v = static_cast<Scalar>(rng.normal(0.0, 3.0));
      exact += static_cast<long double>(v) * static_cast<long double>(v);
    }
    const double got = dse::squaredNormInDouble(x.data(), n);
    // n additions of positive terms: relative error <= n eps (double).
    const long double bound = static_cast<long double>(n + 1) * std::numeric_limits<double>::epsilon() * exact;
    EXPECT_LE(std::fabs(static_cast<long double>(got) - exact), bound) << "n = " << n;
  }
}

TEST(SquaredNormInDouble, MatchesALongDoubleSumInFloatAndDouble) {
  checkAgainstLongDouble<float>();
  checkAgainstLongDouble<double>();
}

// An entry in any lane and in the tail reaches the sum, and so does a non-finite one.
TEST(SquaredNormInDouble, EveryEntryCountsAndNonFiniteEntriesPropagate) {
  for (Index n : {5, 16, 37})
    for (Index i = 0; i < n; ++i) {
      std::vector<float> x(static_cast<std::size_t>(n), 0.0f);
      x[static_cast<std::size_t>(i)] = 3.0f;
      ASSERT_EQ(dse::squaredNormInDouble(x.data(), n), 9.0) << n << " " << i;
      x[static_cast<std::size_t>(i)] = std::numeric_limits<float>::infinity();
      ASSERT_TRUE(std::isinf(dse::squaredNormInDouble(x.data(), n)));
      x[static_cast<std::size_t>(i)] = std::numeric_limits<float>::quiet_NaN();
      ASSERT_TRUE(std::isnan(dse::squaredNormInDouble(x.data(), n)));
    }
  // float's largest value squares without overflow in double.
  const float big[2] = {std::numeric_limits<float>::max(), 1.0f};
  EXPECT_TRUE(std::isfinite(dse::squaredNormInDouble(big, 2)));
}

}  // namespace
