// libFuzzer target: STL (binary or ASCII) -> triangle mesh (dse::parseStl), then its decimation.
#include "fuzz_target.hpp"
#include "model_readers.hpp"

DSE_FUZZ_TARGET(dse::fuzz::readStl)
