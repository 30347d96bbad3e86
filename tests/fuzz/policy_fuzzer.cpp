// libFuzzer target: the policy file (dse::decodePolicy, what dse::loadPolicy runs on a file's bytes).
#include "fuzz_target.hpp"
#include "model_readers.hpp"

DSE_FUZZ_TARGET(dse::fuzz::readPolicy)
