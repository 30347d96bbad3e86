// libFuzzer target: dse::ModelCache::getOrTrain on an arbitrary .config + .dsepol entry.
#include "fuzz_target.hpp"
#include "model_readers.hpp"

DSE_FUZZ_TARGET(dse::fuzz::readModelCache)
