#include "dse/error.hpp"

#include <gtest/gtest.h>

#include <type_traits>

namespace {

TEST(Error, EverySubtypeIsADseErrorAndARuntimeError) {
  static_assert(std::is_base_of_v<std::runtime_error, dse::Error>);
  static_assert(std::is_base_of_v<dse::Error, dse::InvalidArgument>);
  static_assert(std::is_base_of_v<dse::InvalidArgument, dse::DimensionMismatch>);
  static_assert(std::is_base_of_v<dse::Error, dse::ParseError>);
  static_assert(std::is_base_of_v<dse::Error, dse::IoError>);
  static_assert(std::is_base_of_v<dse::Error, dse::NumericalError>);
  try {
    throw dse::DimensionMismatch(dse::formatMessage("weights: expected ", 3, " entries, got ", 4));
  } catch (const dse::Error& e) {
    EXPECT_STREQ(e.what(), "weights: expected 3 entries, got 4");
  }
}

}  // namespace
