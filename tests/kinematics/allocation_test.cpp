// The kinematics hot paths do not allocate after makeData() / IkWorkspace construction.
//
// This test binary counts calls to malloc (dse/testing/heap_allocation_counter.hpp, included here
// and in no other file of the binary).

#include <ceres/jet.h>
#include <gtest/gtest.h>

#include "dse/kinematics/dls_ik.hpp"
#include "dse/kinematics/fr3.hpp"
#include "dse/testing/heap_allocation_counter.hpp"

namespace dse {
namespace {

template <class F>
long allocationsOf(F&& f) {
  if constexpr (!testing::kCountsHeapAllocations) {
    f();
    return -1;
  }
  const long before = testing::heapAllocations();
  f();
  return testing::heapAllocations() - before;
}

// Keeps the compiler from removing an allocation whose result is unused.
void escape(const void* pointer) { asm volatile("" : : "g"(pointer) : "memory"); }

#if DSE_COUNTS_HEAP_ALLOCATIONS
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
#if DSE_COUNTS_HEAP_ALLOCATIONS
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
#if DSE_COUNTS_HEAP_ALLOCATIONS
  EXPECT_EQ(steps, 0);
  EXPECT_EQ(solves, 10) << "one result vector per solve, over " << iterations << " iterations";
#else
  GTEST_SKIP() << "allocation counting needs glibc and no sanitizer";
#endif
}

}  // namespace
}  // namespace dse
