#pragma once
// MCMC correctors between the reverse-diffusion steps (Du et al. 2023, "Reduce, Reuse, Recycle").
//
// A weighted sum of the members' noise predictions is the score of prod_i q_{i,t}^{w_i}, the
// product of the members' diffused marginals at level t; but the reverse process the plain sampler
// runs with it does not carry the product's samples from one level to the next, so its samples are
// not those of the composed (product) distribution. A few MCMC steps at each level, each targeting
// that level's product, correct them; at the last levels the target is the product of the data
// distributions. With eps(x) the composed noise at the step's t and sigma_t^2 = 1 - abar_t, the
// score is s(x) = -eps(x) / sigma_t, and each corrector step is:
//
//   kLangevin  (ULA)   x <- x + eta s(x) + sqrt(2 eta) z,    eta = c sigma_t^2
//   kHmc       (unadjusted HMC, Du et al.'s U-HMC) p ~ N(0, I), then `leapfrog` times
//                      p <- p + h/2 s(x);  x <- x + h p;  p <- p + h/2 s(x),    h = sqrt(2 c) sigma_t
//   kMala      the Langevin proposal x' accepted with probability
//                      min(1, exp(E(x) - E(x') - (|x - x' - eta s(x')|^2 - |x' - x - eta s(x)|^2) / (4 eta)))
//              on the energy E = -log q of the composition; it needs models that state their energy
//              (EnergyScoreModel, dse/diffusion/energy_score_model.hpp), such as the Gaussian models'
//              closed forms and static compositions of them.
//
// The step size scales with the level's noise variance (c = step_size), as in annealed Langevin
// dynamics (Song & Ermon 2019). Corrector steps run before each denoising step, at its t. Their
// random numbers come from streams of the tape's seed that depend only on the row, the step and
// the corrector step, so samples stay bit-identical for any row chunking and thread count.

#include <cmath>
#include <cstdint>
#include <string>

#include "dse/error.hpp"

namespace dse {

enum class CorrectorKind { kNone, kLangevin, kHmc, kMala };

[[nodiscard]] inline const char* correctorName(CorrectorKind k) {
  switch (k) {
    case CorrectorKind::kNone:
      return "none";
    case CorrectorKind::kLangevin:
      return "langevin";
    case CorrectorKind::kHmc:
      return "hmc";
    case CorrectorKind::kMala:
      return "mala";
  }
  return "?";
}

// InvalidArgument naming the known kinds for any other name.
[[nodiscard]] inline CorrectorKind correctorByName(const std::string& name) {
  for (const CorrectorKind k :
       {CorrectorKind::kNone, CorrectorKind::kLangevin, CorrectorKind::kHmc, CorrectorKind::kMala})
    if (name == correctorName(k)) return k;
  throw InvalidArgument(formatMessage("corrector '", name, "' is not one of none, langevin, hmc, mala"));
}

struct CorrectorOptions {
  CorrectorKind kind = CorrectorKind::kNone;
  int steps = 0;            // corrector steps before each denoising step
  double step_size = 0.05;  // c: eta = c sigma_t^2
  int leapfrog = 3;         // kHmc: leapfrog steps per corrector step

  [[nodiscard]] bool enabled() const { return kind != CorrectorKind::kNone && steps > 0; }
};

// InvalidArgument naming the field unless steps >= 0, step_size > 0 and finite, leapfrog >= 1.
inline void validateCorrector(const CorrectorOptions& c) {
  if (c.steps < 0) throw InvalidArgument(formatMessage("CorrectorOptions: steps = ", c.steps, " < 0"));
  if (!(c.step_size > 0.0) || !std::isfinite(c.step_size))
    throw InvalidArgument(formatMessage("CorrectorOptions: step_size = ", c.step_size, " is not > 0"));
  if (c.leapfrog < 1) throw InvalidArgument(formatMessage("CorrectorOptions: leapfrog = ", c.leapfrog, " < 1"));
}

// The stream of the corrector's numbers at denoising step k, corrector step l (of `steps` per
// denoising step): row i's numbers come from Rng(Rng(tape seed, stream)(), i). The tape's own
// streams are its rows, 0..B-1, so the two never meet.
[[nodiscard]] inline std::uint64_t correctorStream(std::uint64_t k, std::uint64_t l, std::uint64_t steps) {
  return 0xc0ffee0000000000ull + k * (steps + 1) + l;
}

}  // namespace dse
