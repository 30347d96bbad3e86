// The kinematics hot paths do not allocate after makeData() / IkWorkspace construction.
//
// Eigen allocates with malloc, not operator new, and EIGEN_RUNTIME_NO_MALLOC cannot be switched on
// in a binary whose precompiled header already includes Eigen. So this test binary counts calls to
// malloc itself: the definitions below replace glibc's for the whole executable and forward to
// glibc's own entry points (__libc_*), which glibc exports for exactly this purpose.

#include <ceres/jet.h>
#include <gtest/gtest.h>

#include <atomic>
#include <cerrno>
#include <cstddef>

#include "dse/kinematics/dls_ik.hpp"
#include "dse/kinematics/fr3.hpp"

// A sanitizer runtime intercepts malloc itself and calls it before this binary's globals exist:
// the counting malloc is left out of sanitizer builds, whose tests then skip.
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
#define DSE_COUNTS_MALLOC 0
#elif defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(thread_sanitizer)
#define DSE_COUNTS_MALLOC 0
#endif
#endif
#if !defined(DSE_COUNTS_MALLOC)
#if defined(__GLIBC__)
#define DSE_COUNTS_MALLOC 1
#else
#define DSE_COUNTS_MALLOC 0
#endif
#endif

#if DSE_COUNTS_MALLOC
namespace {
std::atomic<long> g_allocations{0};
}

extern "C" {
void* __libc_malloc(std::size_t size);
void* __libc_calloc(std::size_t count, std::size_t size);
void* __libc_realloc(void* pointer, std::size_t size);
void* __libc_memalign(std::size_t alignment, std::size_t size);
void __libc_free(void* pointer);

void* malloc(std::size_t size) noexcept {
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  return __libc_malloc(size);
}
void* calloc(std::size_t count, std::size_t size) noexcept {
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  return __libc_calloc(count, size);
}
void* realloc(void* pointer, std::size_t size) noexcept {
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  return __libc_realloc(pointer, size);
}
void* memalign(std::size_t alignment, std::size_t size) noexcept {
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  return __libc_memalign(alignment, size);
}
void* aligned_alloc(std::size_t alignment, std::size_t size) noexcept {
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  return __libc_memalign(alignment, size);
}
int posix_memalign(void** pointer, std::size_t alignment, std::size_t size) noexcept {
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  *pointer = __libc_memalign(alignment, size);
  return *pointer != nullptr ? 0 : ENOMEM;
}
void free(void* pointer) noexcept { __libc_free(pointer); }
}
#endif

namespace dse {
namespace {

template <class F>
long allocationsOf(F&& f) {
#if DSE_COUNTS_MALLOC
  const long before = g_allocations.load();
  f();
  return g_allocations.load() - before;
#else
  f();
  return -1;
#endif
}

// Keeps the compiler from removing an allocation whose result is unused.
void escape(const void* pointer) { asm volatile("" : : "g"(pointer) : "memory"); }

#if DSE_COUNTS_MALLOC
TEST(Allocation, TheCounterSeesEigenAndOperatorNew) {
  EXPECT_EQ(allocationsOf([] {
              Eigen::VectorXd v = Eigen::VectorXd::Zero(100);
              escape(v.data());
            }),
            1);
  EXPECT_EQ(allocationsOf([] {
              int* p = new int(3);
              escape(p);
              delete p;
            }),
            1);
}
#endif

template <class Scalar>
void expectNoAllocationInKinematics(const SerialChain<Scalar>& chain,
                                    const Eigen::Matrix<Scalar, Eigen::Dynamic, 1>& q) {
  auto data = chain.makeData();
  Eigen::Matrix<Scalar, 3, Eigen::Dynamic> points(3, chain.numControlPoints());
  Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic> J_tip(6, chain.dof());
  Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic> J_points(3 * chain.numControlPoints(), chain.dof());
  const long count = allocationsOf([&] {
    for (int k = 0; k < 100; ++k) {
      chain.forwardKinematics(data, q);
      chain.controlPointPositions(data, q, points);
      chain.tipJacobian(data, q, J_tip);
      chain.controlPointJacobians(data, q, J_points);
      (void)chain.linkPose(data, 3);
      (void)chain.tipPose(data, q);
    }
  });
#if DSE_COUNTS_MALLOC
  EXPECT_EQ(count, 0);
#else
  GTEST_SKIP() << "allocation counting needs glibc and no sanitizer";
#endif
}

TEST(Allocation, KinematicsAllocateNothingAfterMakeData) {
  const auto chain = fr3Chain();
  const Eigen::VectorXd q = fr3ReadyPose();
  expectNoAllocationInKinematics(chain, q);
  expectNoAllocationInKinematics(chain.cast<float>(), Eigen::VectorXf(q.cast<float>()));
  using Jet = ceres::Jet<double, 7>;
  Eigen::Matrix<Jet, Eigen::Dynamic, 1> q_jet(7);
  for (Index i = 0; i < 7; ++i) q_jet[i] = Jet(q[i], int(i));
  expectNoAllocationInKinematics(chain.cast<Jet>(), q_jet);
}

TEST(Allocation, IkStepsAllocateNothingAndSolveIkOnlyItsResult) {
  const auto chain = fr3Chain();
  auto data = chain.makeData();
  IkWorkspace<double> workspace(chain);
  const Eigen::VectorXd start = fr3ReadyPose();
  const Eigen::Isometry3d target = chain.tipPose(data, start + Eigen::VectorXd::Constant(7, 0.1));
  Eigen::VectorXd q = start;
  IkOptions position_only;
  position_only.mode = IkMode::kPosition;
  const long steps = allocationsOf([&] {
    for (int k = 0; k < 50; ++k) {
      (void)dlsStep(chain, data, target, q, {}, workspace);
      (void)dlsStep(chain, data, target, q, position_only, workspace);
    }
  });
  int iterations = 0;
  const long solves = allocationsOf([&] {
    for (int k = 0; k < 10; ++k) iterations += solveIk(chain, data, target, start, {}, workspace).iterations;
  });
#if DSE_COUNTS_MALLOC
  EXPECT_EQ(steps, 0);
  EXPECT_EQ(solves, 10) << "one result vector per solve, over " << iterations << " iterations";
#else
  GTEST_SKIP() << "allocation counting needs glibc and no sanitizer";
#endif
}

}  // namespace
}  // namespace dse
