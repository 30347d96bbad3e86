// The oracle here is Eigen's float array sine and cosine, the very code in which GCC 12 warns of
// its own AVX-512 intrinsics' deliberately undefined operand (GCC bug 105593; the library avoids
// it, dse/training/minibatch_sampler.hpp). This file alone silences that warning, before any
// include, and is built without the suite's precompiled header (tests/CMakeLists.txt), which would
// bring the intrinsics in first.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wuninitialized"
#endif

#include "dse/training/minibatch_sampler.hpp"

#include <gtest/gtest.h>

#include <cstring>

#include "dse/rng.hpp"

namespace {

// The minibatch noise's sine and cosine (radiusTimesCosOrSin) keep the bits of Eigen's array
// expression written to the same address (Eigen peels to the destination's alignment), so the
// noise streams, and every model trained on them, are those of earlier versions: every size up to
// 70 at every offset in a 64-byte line, arguments over several periods.
TEST(MinibatchNoise, CosineAndSineHaveTheBitsOfEigensArrayExpression) {
  dse::Rng rng(5);
  dse::Vector<float> radius(90), angle(90), out(90);
  for (dse::Index i = 0; i < 90; ++i) {
    radius[i] = static_cast<float>(rng.uniform(0.1, 3.0));
    angle[i] = static_cast<float>(rng.uniform(-20.0, 20.0));
  }
  int compared = 0;
  for (dse::Index offset = 0; offset < 16; ++offset)
    for (dse::Index n = 1; n <= 70; ++n) {  // from 1: memcmp must not get an empty vector's null data
      const auto r = radius.segment(offset, n).array();
      const auto a = angle.segment(offset, n).array();
      Eigen::Map<dse::Vector<float>> y(out.data() + offset, n);
      y.array() = r * a.cos();
      const dse::Vector<float> cosine = y;
      y.array() = r * a.sin();
      const dse::Vector<float> sine = y;
      const auto bytes = sizeof(float) * static_cast<std::size_t>(n);
      dse::detail::radiusTimesCosOrSin<false>(r.data(), a.data(), y.data(), n);
      ASSERT_EQ(std::memcmp(y.data(), cosine.data(), bytes), 0) << "cos, " << n << " at offset " << offset;
      dse::detail::radiusTimesCosOrSin<true>(r.data(), a.data(), y.data(), n);
      ASSERT_EQ(std::memcmp(y.data(), sine.data(), bytes), 0) << "sin, " << n << " at offset " << offset;
      ++compared;
    }
  EXPECT_EQ(compared, 16 * 70);
}

}  // namespace
