#pragma once
// The composed-policy file: the members and weights of a composition, so that a composed policy
// found by the weight search can be loaded and sampled again.
//
// A text manifest, format version 1, one member per line, each member a policy file
// (dse/persistence/policy_file.hpp) beside the manifest:
//   dse-composed-policy 1
//   member <weight> <policy file, relative to the manifest's directory> <name (rest of the line)>
// Weights are printed with 17 significant digits (they round-trip) and must lie on the simplex.
// Saving writes <manifest stem>.member<i>.dsepol and then the manifest, each atomically, so a
// manifest never names a member file that is not complete. Loading checks the header, every
// line, the weights and every member (ParseError naming the file, line and field; member files
// report their own errors), and that all members share one normaliser. The members may be of
// several model types (ComposedPolicy<M, Ms...>): each member file carries its architecture tag.

#include <cmath>
#include <concepts>
#include <cstdio>
#include <filesystem>
#include <sstream>
#include <string>
#include <string_view>
#include <type_traits>
#include <utility>
#include <variant>
#include <vector>

#include <Eigen/Core>

#include "dse/diffusion/composition.hpp"
#include "dse/error.hpp"
#include "dse/io/atomic_file.hpp"
#include "dse/io/read_file.hpp"
#include "dse/models/diffusion_policy.hpp"
#include "dse/models/fused_mlp_composition.hpp"
#include "dse/models/mlp_denoiser.hpp"
#include "dse/persistence/policy_file.hpp"

namespace dse {

// The members may be of several model types (e.g. an MLP and a DiT): ComposedPolicy<M, Ms...>
// holds each member as a std::variant of their policies, ComposedPolicy<M> as DiffusionPolicy<M>.
// All must share one Scalar. Each member file names its architecture, so loading picks the type.
template <class M, class... Ms>
struct ComposedPolicy {
  using Scalar = typename M::Scalar;
  static_assert((std::same_as<typename Ms::Scalar, Scalar> && ...), "ComposedPolicy: members of one Scalar");
  using Member = std::conditional_t<sizeof...(Ms) == 0, DiffusionPolicy<M>,
                                    std::variant<DiffusionPolicy<M>, DiffusionPolicy<Ms>...>>;

  std::vector<std::string> names;
  std::vector<Member> members;
  Eigen::VectorXd weights;

  // f(member i as its DiffusionPolicy<...>).
  template <class F>
  static decltype(auto) visit(const Member& member, F&& f) {
    if constexpr (sizeof...(Ms) == 0)
      return std::forward<F>(f)(member);
    else
      return std::visit(std::forward<F>(f), member);
  }

  // The composition the sampler runs (InvalidArgument / DimensionMismatch as DynamicComposition).
  [[nodiscard]] DynamicComposition<Scalar> composition() const {
    std::vector<AnyScoreModel<Scalar>> any;
    any.reserve(members.size());
    for (const Member& m : members) any.push_back(visit(m, [](const auto& p) { return AnyScoreModel<Scalar>(p); }));
    return {std::move(any), weights};
  }

  // The same composition fused into one network (dse/models/fused_mlp_composition.hpp), for MLP
  // members; Stored = Eigen::half keeps its weights in half precision.
  template <class Stored = Scalar>
  [[nodiscard]] FusedMlpComposition<Scalar, Stored> fusedComposition() const
      requires(sizeof...(Ms) == 0 && std::same_as<M, MlpDenoiser<Scalar>>) {
    std::vector<const M*> models;
    models.reserve(members.size());
    for (const Member& m : members) models.push_back(&m.model());
    return {models, weights};
  }
};

inline constexpr std::string_view kComposedPolicyHeader = "dse-composed-policy 1";

template <PersistentModel M, PersistentModel... Ms>
void saveComposedPolicy(const ComposedPolicy<M, Ms...>& policy, const std::filesystem::path& path) {
  const std::size_t n = policy.members.size();
  if (n == 0 || policy.names.size() != n || policy.weights.size() != static_cast<Index>(n))
    throw InvalidArgument(formatMessage("saveComposedPolicy: ", n, " members, ", policy.names.size(), " names, ",
                                        policy.weights.size(), " weights"));
  detail::checkSimplexWeights("saveComposedPolicy", policy.weights, static_cast<Index>(n));
  (void)policy.composition();  // one normaliser, one shape
  std::string manifest = std::string(kComposedPolicyHeader) + "\n";
  for (std::size_t i = 0; i < n; ++i) {
    if (policy.names[i].empty() || policy.names[i].find_first_of("\n\r") != std::string::npos)
      throw InvalidArgument(formatMessage("saveComposedPolicy: member ", i, " has an empty or multi-line name"));
    const std::string file = formatMessage(path.stem().string(), ".member", i, ".dsepol");
    ComposedPolicy<M, Ms...>::visit(policy.members[i],
                                    [&](const auto& member) { savePolicy(member, path.parent_path() / file); });
    char weight[32];
    std::snprintf(weight, sizeof weight, "%.17g", policy.weights[static_cast<Index>(i)]);
    manifest += formatMessage("member ", weight, " ", file, " ", policy.names[i], "\n");
  }
  writeFileAtomically(path, manifest);
}

// The composition in the manifest text `manifest`; `source` names it in messages (the manifest's
// path). Each member's file name goes to load_member(file) -> ComposedPolicy<M, Ms...>::Member,
// whose errors propagate. ParseError as described in the header comment.
template <PersistentModel M, PersistentModel... Ms, class LoadMember>
requires std::same_as < std::invoke_result_t<LoadMember&, const std::string&>,
typename ComposedPolicy<M, Ms...>::Member >
    [[nodiscard]] ComposedPolicy<M, Ms...> parseComposedPolicy(std::string_view manifest, std::string_view source,
                                                               LoadMember&& load_member) {
  std::istringstream in{std::string(manifest)};
  const auto fail = [&](int line, const std::string& what) {
    return ParseError(formatMessage(source, ": line ", line, ": ", what));
  };
  std::string line;
  if (!std::getline(in, line) || line != kComposedPolicyHeader)
    throw fail(1, formatMessage("expected the header '", kComposedPolicyHeader, "', found '", line.substr(0, 40), "'"));
  ComposedPolicy<M, Ms...> policy;
  std::vector<double> weights;
  for (int number = 2; std::getline(in, line); ++number) {
    if (line.empty()) continue;
    std::istringstream fields(line);
    std::string keyword, weight_text, file, name;
    fields >> keyword >> weight_text >> file;
    std::getline(fields >> std::ws, name);
    if (keyword != "member") throw fail(number, formatMessage("expected 'member', found '", keyword, "'"));
    if (file.empty() || name.empty()) throw fail(number, "a member needs a weight, a file and a name");
    std::size_t used = 0;
    double w = 0.0;
    try {
      w = std::stod(weight_text, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used != weight_text.size() || !std::isfinite(w))
      throw fail(number, formatMessage("weight '", weight_text, "' is not a finite number"));
    policy.members.push_back(load_member(file));
    policy.names.push_back(name);
    weights.push_back(w);
  }
  if (policy.members.empty()) throw fail(2, "no members");
  policy.weights = Eigen::Map<const Eigen::VectorXd>(weights.data(), static_cast<Index>(weights.size()));
  try {
    (void)policy.composition();
  } catch (const InvalidArgument& e) {
    throw ParseError(formatMessage(source, ": ", e.what()));
  }
  return policy;
}

// Reads the manifest at `path` and its members beside it, each as the model type of M, Ms... its
// file names (decodePolicyOf). IoError if a file cannot be read, ParseError otherwise.
template <PersistentModel M, PersistentModel... Ms>
[[nodiscard]] ComposedPolicy<M, Ms...> loadComposedPolicy(const std::filesystem::path& path) {
  return parseComposedPolicy<M, Ms...>(readFile(path), path.string(),
                                       [&](const std::string& file) -> typename ComposedPolicy<M, Ms...>::Member {
                                         const std::filesystem::path member = path.parent_path() / file;
                                         if constexpr (sizeof...(Ms) == 0)
                                           return loadPolicy<M>(member);
                                         else
                                           return decodePolicyOf<M, Ms...>(readFile(member), member.string());
                                       });
}

}  // namespace dse
