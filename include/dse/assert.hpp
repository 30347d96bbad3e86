#pragma once
// DSE_ASSERT checks an internal invariant in debug builds and compiles to nothing under NDEBUG.
// Violations of a public contract are not asserted: they throw a dse::Error (dse/error.hpp).

#ifdef NDEBUG
#define DSE_ASSERT(condition) static_cast<void>(0)
#else
#include <cstdio>
#include <cstdlib>
#define DSE_ASSERT(condition)                                                                                   \
  ((condition)                                                                                                  \
       ? static_cast<void>(0)                                                                                   \
       : (std::fprintf(stderr, "%s:%d: dse internal invariant violated: %s\n", __FILE__, __LINE__, #condition), \
          std::abort()))
#endif
