// libFuzzer target: .npy (dse::parseNpy), then the bytes as a trajectory dataset file.
#include "data_readers.hpp"
#include "fuzz_target.hpp"

DSE_FUZZ_TARGET(dse::fuzz::readNpy)
