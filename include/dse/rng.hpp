#pragma once
// dse's random number generator: xoshiro256** seeded through SplitMix64.
//
// The standard library's distributions are implementation-defined, so a seed would give different
// numbers under libstdc++ and libc++. dse draws every random number through this class, whose
// uniform and normal variates are fully specified here: the same seed gives the same numbers on
// every platform, compiler and thread count.

#include <cmath>
#include <cstdint>
#include <limits>
#include <numbers>
#include <utility>

namespace dse {

namespace detail {
template <class T>
struct BoxMullerReal {
  using type = typename T::Scalar;  // an Eigen array
};
template <>
struct BoxMullerReal<double> {
  using type = double;
};
template <>
struct BoxMullerReal<float> {
  using type = float;
};
}  // namespace detail

// The Box-Muller transform, in place: u1 in (0, 1] becomes the radius sqrt(-2 log u1) and u2 in
// [0, 1) the angle 2 pi u2; radius cos(angle) and radius sin(angle) are then independent standard
// normals. T is a floating-point number or an Eigen array (evaluated with Eigen's vectorised log
// and sqrt): the one formula behind Rng::normal() and the arrays of noise a trainer draws.
template <class T>
void boxMullerPolar(T& u1, T& u2) {
  using std::log;
  using std::sqrt;
  using Real = typename detail::BoxMullerReal<T>::type;
  u1 = sqrt(Real(-2) * log(u1));
  u2 = Real(2.0 * std::numbers::pi) * u2;
}

class Rng {
 public:
  using result_type = std::uint64_t;

  explicit Rng(std::uint64_t seed = 0) { reseed(seed); }

  // An independent stream: the same (seed, stream) pair always gives the same sequence, and
  // different streams of one seed do not overlap in practice.
  Rng(std::uint64_t seed, std::uint64_t stream) { reseed(seed ^ mix(stream + 0x9E3779B97F4A7C15ull)); }

  void reseed(std::uint64_t seed) {
    std::uint64_t s = seed;
    for (auto& word : state_) word = splitMix(s);
    has_spare_normal_ = false;
  }

  static constexpr result_type min() { return 0; }
  static constexpr result_type max() { return std::numeric_limits<result_type>::max(); }

  result_type operator()() {
    const std::uint64_t result = rotl(state_[1] * 5, 7) * 9;
    const std::uint64_t t = state_[1] << 17;
    state_[2] ^= state_[0];
    state_[3] ^= state_[1];
    state_[1] ^= state_[2];
    state_[0] ^= state_[3];
    state_[2] ^= t;
    state_[3] = rotl(state_[3], 45);
    return result;
  }

  // Uniform on [0, 1) with 53 random bits.
  double uniform() { return static_cast<double>((*this)() >> 11) * 0x1.0p-53; }

  // Uniform on [lo, hi).
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }

  // Uniform integer in [0, n); n > 0. Lemire's nearly-divisionless rejection keeps it unbiased.
  std::uint64_t below(std::uint64_t n) {
    for (;;) {
      __extension__ using Wide = unsigned __int128;  // a 64x64 -> 128-bit product
      const Wide m = static_cast<Wide>((*this)()) * n;
      const auto low = static_cast<std::uint64_t>(m);
      if (low >= n || low >= (-n) % n) return static_cast<std::uint64_t>(m >> 64);
    }
  }

  // The two uniforms of one Box-Muller pair, in this order: u1 in (0, 1] (its log is finite) and
  // u2 in [0, 1).
  std::pair<double, double> boxMullerUniforms() {
    const double u1 = 1.0 - uniform();
    return {u1, uniform()};
  }

  // Standard normal by the Box-Muller transform; the second variate of each pair is kept.
  double normal() {
    if (has_spare_normal_) {
      has_spare_normal_ = false;
      return spare_normal_;
    }
    auto [radius, angle] = boxMullerUniforms();
    boxMullerPolar(radius, angle);
    spare_normal_ = radius * std::sin(angle);
    has_spare_normal_ = true;
    return radius * std::cos(angle);
  }

  double normal(double mean, double stddev) { return mean + stddev * normal(); }

 private:
  static std::uint64_t rotl(std::uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
  static std::uint64_t mix(std::uint64_t z) {
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  static std::uint64_t splitMix(std::uint64_t& s) {
    s += 0x9E3779B97F4A7C15ull;
    return mix(s);
  }

  std::uint64_t state_[4]{};
  double spare_normal_ = 0.0;
  bool has_spare_normal_ = false;
};

}  // namespace dse
