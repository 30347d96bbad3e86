#pragma once
// few_shot's command line: every option, declared on the app by the constructor, and what the
// parsed values imply (applied by apply(), after parsing).
#include <CLI/CLI.hpp>

#include <filesystem>
#include <iostream>
#include <string>
#include <vector>

#include "common/corrector_cli.hpp"
#include "common/member_cli.hpp"
#include "common/sampling_cli.hpp"
#include "dse/pipeline.hpp"

namespace few_shot {

struct CommandLine {
  dse::FewShotSelection selection;
  std::string objective = "held-out";
  int seeds = 1, floor_draws = 5;
  bool priors_only = false;
  int prior_steps = 6000;
  std::string basis = "dct", library_kind = "paper", products = "float";
  dse::PolicyTrainingOptions training_defaults;
  dse::FewShotMemberOptions members;
  dse::FewShotOptions options;
  std::filesystem::path out = "out/few_shot", cache = "out/cache";
  bool no_member_check = false, diagnose_objective = false, no_fold_size_correction = false;
  std::vector<dse::Index> oracle_sizes;
  std::string oracle_form = "dse";
  std::filesystem::path export_dir;
  dse::Index family = 400;
  bool view = false;
  CLI::App& app;
  const dse_tools::MemberCli member_cli;
  const dse_tools::CorrectorCli corrector_cli;

  explicit CommandLine(CLI::App& a)
      : app(a), member_cli(declareFirst(a), members), corrector_cli(declareSampling(a), options.corrector) {
    declareLast(a);
  }
  CommandLine(const CommandLine&) = delete;
  CommandLine& operator=(const CommandLine&) = delete;

  // What the parsed values imply; InvalidArgument for values that do not go together.
  void apply() {
    const bool full = selection.full, study = selection.study;
    selection.skill_given = app.count("--skill") > 0;
    selection.demos_given = app.count("--demos") > 0;
    corrector_cli.apply();
    if (full && study) throw dse::InvalidArgument("few_shot: --full and --study are separate runs");
    if (app.count("--seeds") == 0) seeds = study ? 10 : (full ? 3 : 1);
    if (basis == "identity" && app.count("--clip") == 0) options.clip = 1.0;  // min-max normalised waypoints
    for (dse::Index n : selection.demo_counts)
      if (n < 2) throw dse::InvalidArgument(dse::formatMessage("few_shot: --demos ", n, " < 2 (MMD^2_u needs two)"));
    options.objective = objective == "held-out"            ? dse::SearchObjective::kHeldOut
                        : objective == "held-out-marginal" ? dse::SearchObjective::kHeldOutMarginal
                                                           : dse::SearchObjective::kInSample;
    member_cli.apply();
    options.oracle_form = oracle_form == "bound" ? dse::OracleForm::kBound : dse::OracleForm::kDse;
    options.check_against_member = !no_member_check;
    options.fold_size_correction = !no_fold_size_correction;
    members.log = &std::cout;
    members.trained.basis = basisKind();
    members.trained.coefficients = training_defaults.coefficients;
    members.trained.width = training_defaults.width;
    members.trained.depth = training_defaults.depth;
    training_defaults.bfloat16_products = products == "bf16";
    members.trained.bfloat16_products = training_defaults.bfloat16_products;
    members.fine_tune.bfloat16_products = training_defaults.bfloat16_products;
    options.search.max_iterations = 20;
    options.log = &std::cout;
  }

  // The prior library's options: the priors' recipe, cache and standardisation.
  [[nodiscard]] dse::PriorLibraryOptions libraryOptions() const {
    dse::PriorLibraryOptions library_options;
    library_options.training = training_defaults;
    library_options.training.basis = basisKind();
    library_options.training.steps = prior_steps;
    library_options.cache_directory = cache;
    library_options.standardization_family = family;
    library_options.log = &std::cout;
    library_options.extended = library_kind == "extended";
    return library_options;
  }

 private:
  [[nodiscard]] dse::TemporalBasis::Kind basisKind() const {
    return basis == "identity"  ? dse::TemporalBasis::Kind::kIdentity
           : basis == "bspline" ? dse::TemporalBasis::Kind::kBSpline
                                : dse::TemporalBasis::Kind::kDct;
  }
  // The options before --member, in --help's order.
  CLI::App& declareFirst(CLI::App& app) {
    std::string& skill = selection.skill;
    std::vector<dse::Index>& demo_counts = selection.demo_counts;
    bool &full = selection.full, &study = selection.study;
    app.add_option("--skill", skill, "novel skill: SpiralX, Step, OscX+LineXZ, SMotion, Spring, or any of the library")
        ->capture_default_str();
    app.add_option("--demos", demo_counts, "few-shot demonstration counts")->capture_default_str();
    app.add_option("--seeds", seeds, "seeds per cell; --full defaults to 3, --study to 10")->check(CLI::Range(1, 1000));
    app.add_flag("--full", full, "every skill and demo count of the paper's Tables II-III");
    app.add_flag(
        "--study", study,
        "the few-shot study: every paper skill at 2, 3 and 5 demos (with --full or --study, an explicit --skill "
        "or --demos keeps only those cells, on their own seeds)");
    app.add_option("--library", library_kind,
                   "the priors: paper (the paper's, e.g. the nine base skills) or extended (all 52: the paper's 11 and "
                   "41 variations of the base skills' directions, planes, radii, cycles and amplitudes)")
        ->capture_default_str()
        ->check(CLI::IsMember({"paper", "extended"}));
    app.add_option("--screen-priors", options.screen_priors,
                   "compose only the K priors whose score alone on the demos is lowest (0: every prior)")
        ->capture_default_str()
        ->check(CLI::NonNegativeNumber);
    app.add_option("--objective", objective,
                   "DSE's search objective: held-out (cross-fitted, each demo from its own start), held-out-marginal "
                   "(from every demo's start) or in-sample (the paper's)")
        ->capture_default_str()
        ->check(CLI::IsMember({"held-out", "held-out-marginal", "in-sample"}));
    return app;
  }
  // From --no-member-check to --depth, then the sampling options, before the corrector's.
  CLI::App& declareSampling(CLI::App& app) {
    app.add_flag("--no-member-check", no_member_check,
                 "keep DSE's weights even where its member alone scores as well on another noise tape");
    app.add_option("--member-check-tapes", options.member_check_tapes,
                   "noise tapes on each of which DSE's weights must beat its member alone to be kept")
        ->capture_default_str()
        ->check(CLI::Range(1, 100));
    app.add_flag("--diagnose-objective", diagnose_objective,
                 "also print DSE's held-out objective on the reference (its member trained on every demo) at DSE's, "
                 "the bound's and the member's weights");
    app.add_option("--oracle-sizes", oracle_sizes,
                   "also search DSE's members' weights with DSE's objective on this many independent trajectories of "
                   "the skill (its member trained on every demo): what the search could find without cross-fitting; a "
                   "diagnostic, one per size")
        ->check(CLI::Range(1, 1000));
    app.add_option(
           "--oracle-form", oracle_form,
           "the oracles' objective: dse (DSE's held-out one) or bound (the bound's: MMD-FK against the whole set "
           "from the scoring starts)")
        ->capture_default_str()
        ->check(CLI::IsMember({"dse", "bound"}));
    app.add_flag("--no-fold-size-correction", no_fold_size_correction,
                 "keep the held-out search's prior weights as found for the folds' members (no m/n scaling)");
    app.add_option("--floor-draws", floor_draws, "independent sets of the skill scored as the floor")
        ->capture_default_str()
        ->check(CLI::Range(1, 99));
    app.add_option("--prior-steps", prior_steps, "training steps per prior")
        ->capture_default_str()
        ->check(CLI::PositiveNumber);
    app.add_option("--trained-steps", members.trained.steps, "training steps of the policy trained on the demos")
        ->capture_default_str()
        ->check(CLI::PositiveNumber);
    app.add_option("--fine-tune-steps", members.fine_tune_steps, "candidate fine-tuning step counts (0: the prior)")
        ->capture_default_str();
    app.add_option("--fine-tune-batch", members.fine_tune.batch_size, "fine-tuning batch size")
        ->capture_default_str()
        ->check(CLI::PositiveNumber);
    app.add_option("--fine-tune-lr", members.fine_tune.learning_rate, "fine-tuning learning rate")
        ->capture_default_str()
        ->check(CLI::PositiveNumber);
    app.add_flag("--priors", priors_only, "only the policy-quality gate of every prior (priors.md, priors.png)");
    app.add_option("--export", export_dir,
                   "write --skill's demos (the largest --demos count, seed 1), its 50-trajectory reference and a fresh "
                   "set as .npy into this directory, for dse-fewshot, and exit");
    app.add_option("--standardization-family", family,
                   "smooth motions of up to 5 cycles pooled with the priors' data where the basis' standardisation "
                   "is fitted (0: the priors' data alone)")
        ->capture_default_str()
        ->check(CLI::NonNegativeNumber);
    app.add_option("--basis", basis, "temporal basis of the actions: identity, dct, bspline")
        ->capture_default_str()
        ->check(CLI::IsMember({"identity", "dct", "bspline"}));
    app.add_option("--coefficients", training_defaults.coefficients, "basis coefficients per joint")
        ->capture_default_str()
        ->check(CLI::Range(1, 1 << 16));
    app.add_option("--width", training_defaults.width, "MLP width")->capture_default_str()->check(CLI::PositiveNumber);
    app.add_option("--depth", training_defaults.depth, "MLP hidden layers")
        ->capture_default_str()
        ->check(CLI::PositiveNumber);
    app.add_option("--products", products,
                   "the trainings' matrix products: float, or bf16 (bfloat16 inputs, float sums; "
                   "another set of models, cached apart)")
        ->capture_default_str()
        ->check(CLI::IsMember({"float", "bf16"}));
    dse_tools::addSamplingOptions(app, options);
    return app;
  }
  void declareLast(CLI::App& app) {
    app.add_option("--out", out, "output directory")->capture_default_str();
    dse_tools::addCacheOption(app, cache);
    app.add_flag(
        "--view", view,
        "also write view-<skill>.html: the 3-D viewer page of the demos and rollouts drawn in paths-<skill>.png");
  }
};

}  // namespace few_shot
