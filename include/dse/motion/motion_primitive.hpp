#pragma once
// Task-space motion primitives: a movement as a function of its phase.
//
// A MotionPrimitive is any callable p with `PoseOffset p(double s)` for s in [0, 1]: the offset of
// the end-effector pose at phase s relative to the pose it started from, with p(0) = identity.
// The offset is expressed in the robot's base frame:
//   position(s) = position(0) + offset.position
//   rotation(s) = Exp(offset.rotation) * rotation(0)      (offset.rotation is a rotation vector)
// so "oscillate about X" means about the base X axis wherever the gripper points.
//
// Primitives compose by addition (SpiralX = LineX + CircleX): positions add and rotation vectors
// add. That is the paper's construction of the novel skills from the base skills; for rotation
// vectors about different axes it is the first-order composition, exact when they share an axis.

#include <Eigen/Core>
#include <concepts>
#include <functional>
#include <string>
#include <utility>

namespace dse {

struct PoseOffset {
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
  Eigen::Vector3d rotation = Eigen::Vector3d::Zero();  // rotation vector (axis * angle), base frame

  PoseOffset& operator+=(const PoseOffset& other) {
    position += other.position;
    rotation += other.rotation;
    return *this;
  }
  friend PoseOffset operator+(PoseOffset a, const PoseOffset& b) { return a += b; }
};

template <class P>
concept MotionPrimitive = std::copy_constructible<P> && requires(const P& p, double s) {
  { p(s) } -> std::convertible_to<PoseOffset>;
};

// The sum of several primitives, itself a primitive.
template <MotionPrimitive... Ps>
class SumOfPrimitives {
 public:
  explicit SumOfPrimitives(Ps... parts) : parts_(std::move(parts)...) {}
  PoseOffset operator()(double s) const {
    return std::apply([s](const auto&... p) { return (PoseOffset{} + ... + PoseOffset(p(s))); }, parts_);
  }

 private:
  std::tuple<Ps...> parts_;
};

template <MotionPrimitive A, MotionPrimitive B>
SumOfPrimitives<A, B> operator+(A a, B b) {
  return SumOfPrimitives<A, B>(std::move(a), std::move(b));
}

// A named, type-erased primitive: what skill tables and datasets store.
struct Skill {
  std::string name;
  std::function<PoseOffset(double)> offset;

  PoseOffset operator()(double s) const { return offset(s); }
};

template <MotionPrimitive P>
Skill makeSkill(std::string name, P primitive) {
  return Skill{std::move(name), std::function<PoseOffset(double)>(std::move(primitive))};
}

}  // namespace dse
