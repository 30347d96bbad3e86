// libFuzzer target: URDF -> serial chain (dse::parseUrdfChain), then its kinematics at q = 0.
#include "fuzz_target.hpp"
#include "model_readers.hpp"

DSE_FUZZ_TARGET(dse::fuzz::readUrdf)
