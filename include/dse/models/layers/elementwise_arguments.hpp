#pragma once
// The argument check of dse's element-wise activations (dse/models/layers/gelu.hpp, mish.hpp, silu.hpp):
// an output, or a gradient updated in place, has its input's size.

#include "dse/batch.hpp"
#include "dse/error.hpp"

namespace dse::detail {

// DimensionMismatch unless out_rows x out_cols is rows x cols.
inline void checkElementwiseSizes(const char* who, Index rows, Index cols, Index out_rows, Index out_cols) {
  if (rows != out_rows || cols != out_cols)
    throw DimensionMismatch(
        formatMessage(who, ": the input is ", rows, " x ", cols, ", the output ", out_rows, " x ", out_cols));
}

}  // namespace dse::detail
