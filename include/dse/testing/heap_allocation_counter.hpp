#pragma once
// Counting every heap allocation of a program, to prove that a hot loop allocates nothing.
// Include this header in exactly ONE translation unit of an executable: it defines the program's
// malloc family, which replaces glibc's for the whole executable and forwards to glibc's own entry
// points (__libc_*, exported for exactly this purpose), counting each call. Eigen allocates with
// malloc, not operator new, and operator new calls malloc, so this sees both (EIGEN_RUNTIME_NO_MALLOC
// cannot be switched on where a precompiled header already includes Eigen).
//
// A sanitizer runtime intercepts malloc itself and calls it before this program's globals exist,
// so the counting is left out of sanitizer builds and off glibc: kCountsHeapAllocations says
// whether it is on, and heapAllocations() is then always 0.

#include <atomic>
#include <cstddef>

#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
#define DSE_COUNTS_HEAP_ALLOCATIONS 0
#elif defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(thread_sanitizer) || __has_feature(memory_sanitizer)
#define DSE_COUNTS_HEAP_ALLOCATIONS 0
#endif
#endif
#if !defined(DSE_COUNTS_HEAP_ALLOCATIONS)
#if defined(__GLIBC__)
#define DSE_COUNTS_HEAP_ALLOCATIONS 1
#else
#define DSE_COUNTS_HEAP_ALLOCATIONS 0
#endif
#endif

namespace dse::testing {

inline constexpr bool kCountsHeapAllocations = DSE_COUNTS_HEAP_ALLOCATIONS;
inline std::atomic<long> g_heap_allocations{0};

// Heap allocations of the program so far (0 when not counting).
inline long heapAllocations() { return g_heap_allocations.load(std::memory_order_relaxed); }

}  // namespace dse::testing

#if DSE_COUNTS_HEAP_ALLOCATIONS
#include <cerrno>

extern "C" {
void* __libc_malloc(std::size_t size);
void* __libc_calloc(std::size_t count, std::size_t size);
void* __libc_realloc(void* pointer, std::size_t size);
void* __libc_memalign(std::size_t alignment, std::size_t size);
void __libc_free(void* pointer);

void* malloc(std::size_t size) noexcept {
  dse::testing::g_heap_allocations.fetch_add(1, std::memory_order_relaxed);
  return __libc_malloc(size);
}
void* calloc(std::size_t count, std::size_t size) noexcept {
  dse::testing::g_heap_allocations.fetch_add(1, std::memory_order_relaxed);
  return __libc_calloc(count, size);
}
void* realloc(void* pointer, std::size_t size) noexcept {
  dse::testing::g_heap_allocations.fetch_add(1, std::memory_order_relaxed);
  return __libc_realloc(pointer, size);
}
void* memalign(std::size_t alignment, std::size_t size) noexcept {
  dse::testing::g_heap_allocations.fetch_add(1, std::memory_order_relaxed);
  return __libc_memalign(alignment, size);
}
void* aligned_alloc(std::size_t alignment, std::size_t size) noexcept {
  dse::testing::g_heap_allocations.fetch_add(1, std::memory_order_relaxed);
  return __libc_memalign(alignment, size);
}
int posix_memalign(void** pointer, std::size_t alignment, std::size_t size) noexcept {
  if (alignment % sizeof(void*) != 0 || (alignment & (alignment - 1)) != 0) return EINVAL;
  dse::testing::g_heap_allocations.fetch_add(1, std::memory_order_relaxed);
  void* p = __libc_memalign(alignment, size);
  if (p == nullptr) return ENOMEM;
  *pointer = p;
  return 0;
}
void free(void* pointer) noexcept { __libc_free(pointer); }
}
#endif
