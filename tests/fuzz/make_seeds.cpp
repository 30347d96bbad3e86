// Writes the binary seeds of the policy and model-cache fuzzers (the committed files under
// tests/fuzz/corpus/{policy,model_cache}/ came from it): dse_fuzz_seeds <corpus directory>.
#include <cstdio>
#include <filesystem>
#include <string>

#include "model_readers.hpp"

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: %s <corpus directory>\n", argv[0]);
    return 2;
  }
  namespace fs = std::filesystem;
  using namespace dse::fuzz;
  const fs::path corpus = argv[1];
  const auto write = [&](const fs::path& file, const std::string& bytes) {
    fs::create_directories((corpus / file).parent_path());
    dse::writeFileAtomically(corpus / file, bytes);
  };
  const std::string identity = dse::encodePolicy(tinyPolicy(1));
  write("policy/identity.dsepol", identity);
  write("policy/dct.dsepol", dse::encodePolicy(tinyPolicy(3, true)));
  // Format version 1: no basis section (24 bytes after the normaliser of dof 2), the identity basis.
  std::string v1 = identity;
  const std::size_t basis_at = 8 + 4 + 4 + 3 + 4 + 5 * 8 + 4 + 3 * 8 + 4 + 8 + 2 * 2 * 8;
  v1.erase(basis_at, 24);
  v1[8] = 1;
  write("policy/version1.dsepol", withPolicyChecksum(v1));
  (void)dse::decodePolicy<Model>(withPolicyChecksum(v1), "version1");  // the seed must load
  const std::string cached = dse::encodePolicy(tinyPolicy(7));
  write("model_cache/hit.bin", cacheConfig().text() + cached);
  write("model_cache/other_config.bin", "seed = 8\nlr = 0.001\nname = fuzz\n" + cached);
  write("model_cache/dct_policy.bin", cacheConfig().text() + dse::encodePolicy(tinyPolicy(3, true)));
  return 0;
}
