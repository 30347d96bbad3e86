#pragma once
// ErasedValue: one value whose type its user picks at run time, created on first use. It holds
// what code that does not know a model's type keeps for it: AnyScoreModel's workspace, and the
// linearization a model records for its VJP (dse/diffusion/linearizing_score_model.hpp), of which
// a sampler trace keeps one per member, step and row chunk.
//
// get<T>() returns the T held, after default-constructing it if the value is empty or holds
// another type (one allocation; none while the type stays the same). find<T>() never creates.
// Movable, not copyable.

#include <memory>

namespace dse {

class ErasedValue {
 public:
  ErasedValue() = default;

  template <class T>
  T& get() {
    if (auto* holder = dynamic_cast<Holder<T>*>(impl_.get())) return holder->value;
    auto fresh = std::make_unique<Holder<T>>();
    T& value = fresh->value;
    impl_ = std::move(fresh);
    return value;
  }

  // The T held, or nullptr if the value is empty or holds another type.
  template <class T>
  [[nodiscard]] const T* find() const {
    const auto* holder = dynamic_cast<const Holder<T>*>(impl_.get());
    return holder ? &holder->value : nullptr;
  }

  [[nodiscard]] bool empty() const { return impl_ == nullptr; }

 private:
  struct Erased {
    virtual ~Erased() = default;
  };
  template <class T>
  struct Holder final : Erased {
    T value;
  };

  std::unique_ptr<Erased> impl_;
};

}  // namespace dse
