#pragma once
// The readers of outside data that need dse::urdf or the pipeline: URDF -> chain, STL -> mesh, the
// policy file, the composed-policy manifest and the model cache's lookup. Same contract as data_readers.hpp:
// each takes arbitrary bytes and returns; a dse::Error is swallowed, anything else is a finding.

#include <unistd.h>

#include <cstdint>
#include <filesystem>
#include <map>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>

#include "data_readers.hpp"
#include "dse/io/atomic_file.hpp"
#include "dse/models/mlp_denoiser.hpp"
#include "dse/persistence/composed_policy_file.hpp"
#include "dse/persistence/policy_file.hpp"
#include "dse/pipeline/config_text.hpp"
#include "dse/pipeline/model_cache.hpp"
#include "dse/rng.hpp"
#include "dse/urdf/stl_mesh.hpp"
#include "dse/urdf/urdf_chain.hpp"
#include "dse/view/view_mesh.hpp"

namespace dse::fuzz {

using Model = MlpDenoiser<float>;
using Policy = DiffusionPolicy<Model>;

// A policy of horizon 4 x dof 2 small enough for a seed: the identity basis, or a standardised DCT
// of 2 coefficients; `shift` sets the min-max normaliser's shift (members must share one).
inline Policy tinyPolicy(std::uint64_t seed, bool dct = false, double shift = 0.25) {
  const Index horizon = 4, dof = 2, coefficients = dct ? 2 : horizon;
  TemporalBasis basis;
  if (dct)
    basis = TemporalBasis::dct(horizon, coefficients)
                .withStandardization(Normalizer(Normalizer::Kind::kGaussian,
                                                Eigen::VectorXd::Constant(coefficients * dof, 0.125),
                                                Eigen::VectorXd::Constant(coefficients * dof, 2.0)));
  Rng rng(seed);
  return {
      Model(MlpArchitecture{coefficients * dof, dof, 4, 1, 2}, rng),
      BetaSchedule::cosine(4),
      Normalizer(Normalizer::Kind::kMinMax, Eigen::VectorXd::Constant(dof, shift), Eigen::VectorXd::Constant(dof, 0.5)),
      horizon,
      dof,
      std::move(basis)};
}

// `bytes` with their last 4 bytes replaced by the CRC-32 of the others, as the policy file ends:
// without it almost every mutation would stop at the checksum.
inline std::string withPolicyChecksum(std::string_view bytes) {
  std::string out(bytes);
  if (out.size() >= 4) storeLittleEndian32(out, out.size() - 4, crc32(bytes.substr(0, bytes.size() - 4)));
  return out;
}

// FK, control points and the tip Jacobian of `chain` at the zero configuration must be finite.
inline void checkFiniteKinematics(const SerialChain<double>& chain) {
  auto data = chain.makeData();
  const Eigen::VectorXd q = Eigen::VectorXd::Zero(chain.dof());
  Eigen::Matrix3Xd points(3, chain.numControlPoints());
  chain.controlPointPositions(data, q, points);
  Eigen::MatrixXd jacobian(6, chain.dof());
  chain.tipJacobian(data, q, jacobian);
  for (Index f = 0; f < chain.numFrames(); ++f)
    if (!chain.linkPose(data, f).matrix().allFinite())
      throw Finding("FK at q = 0: frame " + chain.linkNames()[static_cast<std::size_t>(f)] + " is not finite");
  if (!points.allFinite() || !jacobian.allFinite()) throw Finding("FK at q = 0: control points or Jacobian not finite");
}

// parseUrdfChain with the default options and, with lenient limits, towards each of the first
// links as the tip; every chain's kinematics at zero.
inline void readUrdf(std::string_view bytes) {
  const std::string xml(bytes);
  const auto chainTo = [&](const UrdfChainOptions& options) {
    attempt([&] { checkFiniteKinematics(parseUrdfChain(xml, options, "fuzz.urdf")); });
  };
  chainTo({});
  std::vector<std::string> links;  // the first 4 <link> names, read with TinyXML as urdfdom reads them
  TiXmlDocument doc;
  if (detail::xmlNestingDepth(xml) <= detail::kMaxUrdfNesting) doc.Parse(xml.c_str());  // else: stack overflow
  if (const TiXmlElement* robot = doc.Error() ? nullptr : doc.FirstChildElement("robot"))
    for (const TiXmlElement* link = robot->FirstChildElement("link"); link && links.size() < 4;
         link = link->NextSiblingElement("link"))
      if (const char* name = link->Attribute("name")) links.emplace_back(name);
  for (const std::string& tip : links) chainTo({.base_link = "", .tip_link = tip, .require_limits = false});
}

// parseStl (binary or ASCII): a mesh that loads has finite vertices and indices below their count,
// and so does its decimation to a few triangles (dse/view/view_mesh.hpp).
inline void readStl(std::string_view bytes) {
  const auto check = [](const TriangleMesh& mesh, const char* what) {
    if (!mesh.vertices.allFinite()) throw Finding(std::string(what) + ": a vertex is not finite");
    if (mesh.triangleCount() > 0 && mesh.triangles.maxCoeff() >= static_cast<std::uint32_t>(mesh.vertexCount()))
      throw Finding(std::string(what) + ": a triangle index beyond the vertices");
  };
  attempt([&] {
    const TriangleMesh mesh = parseStl(bytes, "fuzz.stl");
    check(mesh, "parseStl");
    check(decimateMesh(mesh, 4), "decimateMesh");
  });
}

// decodePolicy as float and double, on the bytes as given and with the checksum made to match; a
// policy that loads must encode and load again.
inline void readPolicy(std::string_view bytes) {
  attempt([&] { (void)decodePolicy<Model>(bytes, "fuzz.dsepol"); });
  const std::string fixed = withPolicyChecksum(bytes);
  attempt([&] {
    const Policy policy = decodePolicy<Model>(fixed, "fuzz.dsepol");
    try {
      (void)decodePolicy<Model>(encodePolicy(policy), "re-encoded");
    } catch (const Error& e) {
      throw Finding(std::string("a loaded policy does not load after encodePolicy: ") + e.what());
    }
  });
  attempt([&] { (void)decodePolicy<MlpDenoiser<double>>(fixed, "fuzz.dsepol"); });
}

// parseComposedPolicy on the manifest text; its members come from a fixed set of files: a.dsepol
// and b.dsepol share a normaliser, c.dsepol has another one (DCT basis), any other name is missing.
inline void readComposedPolicy(std::string_view bytes) {
  static const std::map<std::string, Policy, std::less<>> members{
      {"a.dsepol", tinyPolicy(1)}, {"b.dsepol", tinyPolicy(2)}, {"c.dsepol", tinyPolicy(3, true, -1.0)}};
  attempt([&] {
    const ComposedPolicy<Model> composed =
        parseComposedPolicy<Model>(bytes, "fuzz.composed", [&](const std::string& file) {
          const auto it = members.find(file);
          if (it == members.end()) throw IoError(file + ": no such member file");
          return it->second;
        });
    (void)composed.composition();
  });
}

// The bytes split at the first policy magic: the text before it and the policy file from it on.
inline std::pair<std::string_view, std::string_view> splitCacheEntry(std::string_view bytes) {
  const std::size_t at = std::min(bytes.find(detail::kPolicyMagic), bytes.size());
  return {bytes.substr(0, at), bytes.substr(at)};
}

// The cache configuration the fuzzer looks up.
inline ConfigText cacheConfig() {
  ConfigText config;
  config.add("seed", 7).add("lr", 1e-3).add("name", "fuzz");
  return config;
}

// ModelCache::getOrTrain on an entry whose .config and .dsepol files hold the two halves of `bytes`
// (the policy with its checksum made to match): it hits or retrains, and afterwards hits.
inline void readModelCache(std::string_view bytes) {
  // One directory per process, removed at exit; on tmpfs when there is one (the cache fsyncs).
  static const struct Directory {
    std::filesystem::path path;
    Directory() {
      const std::filesystem::path shm("/dev/shm");
      path = (std::filesystem::is_directory(shm) ? shm : std::filesystem::temp_directory_path()) /
             ("dse_fuzz_model_cache_" + std::to_string(::getpid()));
    }
    ~Directory() {
      std::error_code ec;
      std::filesystem::remove_all(path, ec);
    }
  } directory;
  const std::filesystem::path& dir = directory.path;
  std::filesystem::create_directories(dir);
  static const ConfigText config = cacheConfig();
  ModelCache cache(dir);
  const auto [text, policy] = splitCacheEntry(bytes);
  std::filesystem::path policy_path = cache.entryPath("fuzz", config), config_path = policy_path;
  config_path.replace_extension(".config");
  writeFileAtomically(config_path, text);
  writeFileAtomically(policy_path, withPolicyChecksum(policy));
  int trained = 0;
  const auto train = [&] {
    ++trained;
    return tinyPolicy(7);
  };
  (void)cache.getOrTrain<Model>("fuzz", config, train);
  if (trained != (cache.hits() == 0 ? 1 : 0) || (cache.hits() == 1 && text != config.text()))
    throw Finding("ModelCache: a lookup neither hit on the exact text nor retrained");
  (void)cache.getOrTrain<Model>("fuzz", config, train);
  if (cache.hits() + trained != 2 || trained > 1) throw Finding("ModelCache: a stored entry does not hit");
}

}  // namespace dse::fuzz
