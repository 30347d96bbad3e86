#pragma once
// The message of the E that f() throws, for tests that assert on what an error says: "no
// exception", or "wrong exception type: ..." when f throws another std::exception.
#include <exception>
#include <string>

namespace dse_tests {

template <class E, class F>
std::string messageOf(F&& f) {
  try {
    f();
  } catch (const E& e) {
    return e.what();
  } catch (const std::exception& e) {
    return std::string("wrong exception type: ") + e.what();
  }
  return "no exception";
}

}  // namespace dse_tests
