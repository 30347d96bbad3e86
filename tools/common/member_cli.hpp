#pragma once
// DSE's few-shot member on the command line, shared by few_shot and dse-fewshot:
//   --member fine-tuned|trained|chosen (default chosen)  --choose-trained-from N (default 10)
// The constructor declares them on the app; apply() (after parsing) sets FewShotMemberOptions.

#include <CLI/CLI.hpp>
#include <string>

#include "dse/pipeline/few_shot_members.hpp"

namespace dse_tools {

class MemberCli {
 public:
  MemberCli(CLI::App& app, dse::FewShotMemberOptions& options) : options_(&options) {
    app.add_option("--member", member_,
                   "DSE's few-shot member: fine-tuned (a prior fine-tuned on the demos), trained, or chosen (the "
                   "lower held-out score of the two recipes over the folds, from --choose-trained-from demos)")
        ->capture_default_str()
        ->check(CLI::IsMember({"fine-tuned", "trained", "chosen"}));
    app.add_option("--choose-trained-from", options.choose_trained_from,
                   "--member chosen: the fewest demos at which the trained recipe is tried")
        ->capture_default_str()
        ->check(CLI::Range(2, 100000));
  }

  void apply() const { options_->member = dse::fewShotMemberByName(member_); }
  [[nodiscard]] const std::string& name() const { return member_; }

 private:
  std::string member_ = dse::fewShotMemberName(dse::FewShotMember::kChosen);
  dse::FewShotMemberOptions* options_;
};

}  // namespace dse_tools
