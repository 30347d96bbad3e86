#pragma once
// LLVMFuzzerTestOneInput for one reader of data_readers.hpp / model_readers.hpp. An exception that
// escapes the reader (anything but a dse::Error, which the readers swallow) aborts the run, which
// libFuzzer reports as a crash and saves the input.

#include <cstddef>
#include <cstdint>
#include <string_view>

#define DSE_FUZZ_TARGET(reader)                                                       \
  extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) { \
    reader(std::string_view(reinterpret_cast<const char*>(data), size));              \
    return 0;                                                                         \
  }
