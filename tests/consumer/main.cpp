// A downstream program: includes dse's umbrella header and uses each component once.
#include <dse/dse.hpp>

#include <cstdio>

int main() {
  std::printf("dse %s\n", dse::kVersionString);
  return dse::kVersionMajor == DSE_VERSION_MAJOR ? 0 : 1;
}
