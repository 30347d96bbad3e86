#pragma once
// The composed-policy file: the members and weights of a composition, so that a composed policy
// found by the weight search can be loaded and sampled again.
//
// A text manifest, format version 1, one member per line, each member a policy file
// (dse/io/policy_file.hpp) beside the manifest:
//   dse-composed-policy 1
//   member <weight> <policy file, relative to the manifest's directory> <name (rest of the line)>
// Weights are printed with 17 significant digits (they round-trip) and must lie on the simplex.
// Saving writes <manifest stem>.member<i>.dsepol and then the manifest, each atomically, so a
// manifest never names a member file that is not complete. Loading checks the header, every
// line, the weights and every member (ParseError naming the file, line and field; member files
// report their own errors), and that all members share one normaliser.

#include <cmath>
#include <concepts>
#include <cstdio>
#include <filesystem>
#include <sstream>
#include <string>
#include <string_view>
#include <type_traits>
#include <vector>

#include <Eigen/Core>

#include "dse/diffusion/composition.hpp"
#include "dse/error.hpp"
#include "dse/io/atomic_file.hpp"
#include "dse/io/policy_file.hpp"
#include "dse/io/read_file.hpp"
#include "dse/models/diffusion_policy.hpp"

namespace dse {

template <class M>
struct ComposedPolicy {
  std::vector<std::string> names;
  std::vector<DiffusionPolicy<M>> members;
  Eigen::VectorXd weights;

  // The composition the sampler runs (InvalidArgument / DimensionMismatch as DynamicComposition).
  [[nodiscard]] DynamicComposition<typename M::Scalar> composition() const {
    std::vector<AnyScoreModel<typename M::Scalar>> any(members.begin(), members.end());
    return {std::move(any), weights};
  }
};

inline constexpr std::string_view kComposedPolicyHeader = "dse-composed-policy 1";

template <PersistentModel M>
void saveComposedPolicy(const ComposedPolicy<M>& policy, const std::filesystem::path& path) {
  const std::size_t n = policy.members.size();
  if (n == 0 || policy.names.size() != n || policy.weights.size() != static_cast<Index>(n))
    throw InvalidArgument(detail::message("saveComposedPolicy: ", n, " members, ", policy.names.size(), " names, ",
                                          policy.weights.size(), " weights"));
  detail::checkSimplexWeights("saveComposedPolicy", policy.weights, static_cast<Index>(n));
  (void)policy.composition();  // one normaliser, one shape
  std::string manifest = std::string(kComposedPolicyHeader) + "\n";
  for (std::size_t i = 0; i < n; ++i) {
    if (policy.names[i].empty() || policy.names[i].find_first_of("\n\r") != std::string::npos)
      throw InvalidArgument(detail::message("saveComposedPolicy: member ", i, " has an empty or multi-line name"));
    const std::string file = detail::message(path.stem().string(), ".member", i, ".dsepol");
    savePolicy(policy.members[i], path.parent_path() / file);
    char weight[32];
    std::snprintf(weight, sizeof weight, "%.17g", policy.weights[static_cast<Index>(i)]);
    manifest += detail::message("member ", weight, " ", file, " ", policy.names[i], "\n");
  }
  writeFileAtomically(path, manifest);
}

// The composition in the manifest text `manifest`; `source` names it in messages (the manifest's
// path). Each member's file name goes to load_member(file) -> DiffusionPolicy<M>, whose errors
// propagate. ParseError as described in the header comment.
template <PersistentModel M, class LoadMember>
  requires std::same_as<std::invoke_result_t<LoadMember&, const std::string&>, DiffusionPolicy<M>>
[[nodiscard]] ComposedPolicy<M> parseComposedPolicy(std::string_view manifest, std::string_view source,
                                                    LoadMember&& load_member) {
  std::istringstream in{std::string(manifest)};
  const auto fail = [&](int line, const std::string& what) {
    return ParseError(detail::message(source, ": line ", line, ": ", what));
  };
  std::string line;
  if (!std::getline(in, line) || line != kComposedPolicyHeader)
    throw fail(1, detail::message("expected the header '", kComposedPolicyHeader, "', found '",
                                  line.substr(0, 40), "'"));
  ComposedPolicy<M> policy;
  std::vector<double> weights;
  for (int number = 2; std::getline(in, line); ++number) {
    if (line.empty()) continue;
    std::istringstream fields(line);
    std::string keyword, weight_text, file, name;
    fields >> keyword >> weight_text >> file;
    std::getline(fields >> std::ws, name);
    if (keyword != "member") throw fail(number, detail::message("expected 'member', found '", keyword, "'"));
    if (file.empty() || name.empty()) throw fail(number, "a member needs a weight, a file and a name");
    std::size_t used = 0;
    double w = 0.0;
    try {
      w = std::stod(weight_text, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used != weight_text.size() || !std::isfinite(w))
      throw fail(number, detail::message("weight '", weight_text, "' is not a finite number"));
    policy.members.push_back(load_member(file));
    policy.names.push_back(name);
    weights.push_back(w);
  }
  if (policy.members.empty()) throw fail(2, "no members");
  policy.weights = Eigen::Map<const Eigen::VectorXd>(weights.data(), static_cast<Index>(weights.size()));
  try {
    (void)policy.composition();
  } catch (const InvalidArgument& e) {
    throw ParseError(detail::message(source, ": ", e.what()));
  }
  return policy;
}

// Reads the manifest at `path` and its members beside it (loadPolicy). IoError if a file cannot be
// read, ParseError otherwise.
template <PersistentModel M>
[[nodiscard]] ComposedPolicy<M> loadComposedPolicy(const std::filesystem::path& path) {
  return parseComposedPolicy<M>(readFile(path), path.string(),
                                [&](const std::string& file) { return loadPolicy<M>(path.parent_path() / file); });
}

}  // namespace dse
