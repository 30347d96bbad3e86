#pragma once
// PriorLibrary: the pipeline's base policies (paper §IV-A): the nine base skills LineX/Y/Z,
// CircleX/Y/Z, OscX/Y/Z and the two multimodal sets Line+X/+Y and Line+X/-Y, each trained on
// generated DLS-IK demonstrations, on demand, through a ModelCache. With options.extended, also
// the 41 skills of libraryExtensionSkills (dse/motion/skill_library.hpp): 52 priors.
//
// Construction generates every prior's dataset (cheap next to training) and fits
// the one min-max normaliser every policy of the pipeline shares, few-shot policies included, over
// all of them, and the temporal basis' coefficient standardisation likewise; both therefore depend only on the
// library's options, never on which priors or which novel skill an experiment uses, and a cached prior serves every
// experiment. The extension's data is generated after that fit and does not enter it, so the 11
// priors are the same policies (the same cache entries) in either library. Dataset i (in
// allNames() order) is generated with seed options.seed * 1000 + i; the policy of prior i trains
// with seed options.seed * 1000 + 500 + i.

#include <algorithm>
#include <concepts>
#include <cstdint>
#include <map>
#include <ostream>
#include <string>
#include <vector>

#include "dse/data/normalizer.hpp"
#include "dse/data/trajectory_dataset.hpp"
#include "dse/error.hpp"
#include "dse/kinematics/kinematic_chain.hpp"
#include "dse/motion/demonstration_generator.hpp"
#include "dse/motion/motion_family.hpp"
#include "dse/motion/skill_library.hpp"
#include "dse/motion/skill_mixture.hpp"
#include "dse/pipeline/model_cache.hpp"
#include "dse/pipeline/policy_training.hpp"

namespace dse {

struct PriorLibraryOptions {
  Index demos_per_prior = 200;
  // Trajectories of smoothMotionFamily (dse/motion/motion_family.hpp) pooled with the priors' data
  // where the basis' coefficient standardisation is fitted, each scale at least the family's own
  // (0: the priors' data alone), so that a demonstrated skill with more cycles than any prior lies
  // inside the sampler's clip.
  Index standardization_family = 0;
  MotionFamilyOptions family{};
  DemonstrationOptions demonstrations{};  // horizon, tolerances; the seed is set per prior
  PolicyTrainingOptions training{};       // the seed is set per prior
  int train_steps_T = 100;                // cosine schedule length
  std::uint64_t seed = 1;
  bool extended = false;                  // also the 41 skills of libraryExtensionSkills
  std::filesystem::path cache_directory;  // empty: train every time
  std::ostream* log = nullptr;            // progress and cache events
};

class PriorLibrary {
 public:
  // The prior names, in a fixed order.
  static const std::vector<std::string>& names() {
    static const std::vector<std::string> all = {"LineX", "LineY", "LineZ", "CircleX",   "CircleY",  "CircleZ",
                                                 "OscX",  "OscY",  "OscZ",  "Line+X/+Y", "Line+X/-Y"};
    return all;
  }
  static std::vector<std::string> baseNames() { return {names().begin(), names().begin() + 9}; }
  // This library's priors: names(), then, extended, the extension's skills in their order.
  [[nodiscard]] const std::vector<std::string>& allNames() const { return all_names_; }

  // Throws as generateDemonstrations for bad demonstration options.
  template <ManipulatorChain Chain>
  requires std::same_as<typename Chain::Scalar, double> PriorLibrary(const Chain& chain, const Eigen::VectorXd& home,
                                                                     PriorLibraryOptions options)
      : options_(std::move(options)),
        schedule_(BetaSchedule::cosine(options_.train_steps_T)),
        cache_(options_.cache_directory, options_.log),
        all_names_(names()) {
    generateData(chain, home);
    Batch<double> all(0, options_.demonstrations.horizon * chain.dof());
    for (const TrajectoryDataset& data : data_) {
      all.conservativeResize(all.rows() + data.count(), Eigen::NoChange);
      all.bottomRows(data.count()) = data.trajectories();
    }
    normalizer_ = Normalizer::fit(Normalizer::Kind::kMinMax, all, chain.dof());
    fitBasis(chain, home, std::move(all));
    if (!options_.extended) return;
    for (const Skill& skill : libraryExtensionSkills()) all_names_.push_back(skill.name);
    generateData(chain, home);
  }

  [[nodiscard]] const Normalizer& normalizer() const { return normalizer_; }
  // The temporal basis every policy shares, standardised on all priors' data (fitTrainingBasis).
  [[nodiscard]] const TemporalBasis& basis() const { return basis_; }
  [[nodiscard]] const BetaSchedule& schedule() const { return schedule_; }
  [[nodiscard]] const PriorLibraryOptions& options() const { return options_; }
  [[nodiscard]] ModelCache& cache() { return cache_; }

  // InvalidArgument for an unknown name.
  [[nodiscard]] const TrajectoryDataset& data(const std::string& name) const { return data_[indexOf(name)]; }

  // The configuration prior `name` trains from (its cache key). InvalidArgument for an unknown name.
  [[nodiscard]] ConfigText config(const std::string& name) const {
    const std::size_t i = indexOf(name);
    PolicyTrainingOptions training = options_.training;
    training.seed = options_.seed * 1000 + 500 + i;
    return policyTrainingConfig(data_[i], normalizer_, basis_, schedule_, training);
  }

  // The prior as a base to fine-tune from: its policy and configuration.
  [[nodiscard]] BasePolicy base(const std::string& name) { return {name, policy(name), config(name)}; }

  // The trained policy of prior `name`, trained (or loaded from the cache) on first use.
  const PipelinePolicy& policy(const std::string& name) {
    const std::size_t i = indexOf(name);
    if (auto it = policies_.find(i); it != policies_.end()) return it->second;
    PolicyTrainingOptions training = options_.training;
    training.seed = options_.seed * 1000 + 500 + i;
    const ConfigText config = this->config(name);
    PipelinePolicy policy = cache_.getOrTrain<MlpDenoiser<float>>(name, config, [&] {
      if (options_.log)
        *options_.log << "training prior " << name << " on " << data_[i].count() << " trajectories, " << training.steps
                      << " steps\n";
      return trainPolicy(data_[i], normalizer_, basis_, schedule_, training, options_.log);
    });
    return policies_.emplace(i, std::move(policy)).first->second;
  }

 private:
  // Generates the data of every name in all_names_ not generated yet.
  template <ManipulatorChain Chain>
  void generateData(const Chain& chain, const Eigen::VectorXd& home) {
    for (std::size_t i = data_.size(); i < all_names_.size(); ++i) {
      DemonstrationOptions demo = options_.demonstrations;
      demo.seed = options_.seed * 1000 + i;
      data_.push_back(
          generateDemonstrations(chain, home, mixtureByName(all_names_[i]), options_.demos_per_prior, demo));
    }
  }

  // The basis' standardisation on `all` (the 11 priors' data), with the smooth-motion family.
  template <ManipulatorChain Chain>
  void fitBasis(const Chain& chain, const Eigen::VectorXd& home, Batch<double> all) {
    const Index horizon = options_.demonstrations.horizon;
    if (options_.standardization_family == 0) {
      basis_ = fitTrainingBasis(options_.training, normalizer_, all, horizon);
      return;
    }
    DemonstrationOptions demo = options_.demonstrations;
    demo.seed = options_.seed * 1000 + 999;
    const TrajectoryDataset family = generateDemonstrations(
        chain, home, smoothMotionFamily(options_.standardization_family, demo.seed, options_.family),
        options_.standardization_family, demo);
    all.conservativeResize(all.rows() + family.count(), Eigen::NoChange);
    all.bottomRows(family.count()) = family.trajectories();
    basis_ = fitTrainingBasis(options_.training, normalizer_, all, horizon);
    if (!basis_.isStandardized()) return;
    // Pooled, the priors' many trajectories set each coefficient's scale and shrink the family's
    // share of it; a coefficient the priors hardly use must still be as wide as the family needs.
    const Normalizer& pooled = basis_.standardization();
    const Eigen::VectorXd& family_scale =
        fitTrainingBasis(options_.training, normalizer_, family.trajectories(), horizon).standardization().scale();
    basis_ =
        basis_.withStandardization(Normalizer(pooled.kind(), pooled.shift(), pooled.scale().cwiseMax(family_scale)));
  }

  std::size_t indexOf(const std::string& name) const {
    const auto& all = all_names_;
    const auto it = std::find(all.begin(), all.end(), name);
    if (it == all.end()) {
      std::string known;
      for (const auto& n : all) known += (known.empty() ? "" : ", ") + n;
      throw InvalidArgument(formatMessage("PriorLibrary: unknown prior '", name, "' (known: ", known, ")"));
    }
    return static_cast<std::size_t>(it - all.begin());
  }

  PriorLibraryOptions options_;
  BetaSchedule schedule_;
  ModelCache cache_;
  std::vector<TrajectoryDataset> data_;
  Normalizer normalizer_;
  TemporalBasis basis_;
  std::map<std::size_t, PipelinePolicy> policies_;
  std::vector<std::string> all_names_;
};

}  // namespace dse
