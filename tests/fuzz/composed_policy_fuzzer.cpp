// libFuzzer target: the composed-policy manifest (dse::parseComposedPolicy, what
// dse::loadComposedPolicy runs on a file's text).
#include "fuzz_target.hpp"
#include "model_readers.hpp"

DSE_FUZZ_TARGET(dse::fuzz::readComposedPolicy)
