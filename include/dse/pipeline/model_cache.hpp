#pragma once
// ModelCache: trained policies on disk, keyed by the full configuration that produced them, so a
// rerun of an experiment reuses every model it has trained before.
//
// An entry is two files in the cache directory, written atomically in this order:
//   <name>-<fingerprint>.dsepol   the policy file (dse/persistence/policy_file.hpp)
//   <name>-<fingerprint>.config   the ConfigText it was trained from
// where <name> is the caller's label with every character outside [A-Za-z0-9_-] replaced by '_'.
// A lookup hits only when both files exist, the stored text equals the configuration exactly and
// the policy file loads; anything else (a missing half, a fingerprint collision, a damaged file)
// is a miss that retrains and overwrites the entry, reported on the log. A cache with an empty
// directory never stores anything.
//
// The configuration must determine the model: callers include the training data's fingerprint,
// the normaliser, the schedule and every training option (dse/pipeline/policy_training.hpp).
// Thread-safety: none; one cache per thread (different processes are safe, as writes are atomic
// renames, but may train the same entry twice).

#include <cctype>
#include <concepts>
#include <filesystem>
#include <optional>
#include <ostream>
#include <string>
#include <string_view>
#include <type_traits>
#include <utility>

#include "dse/error.hpp"
#include "dse/io/atomic_file.hpp"
#include "dse/io/read_file.hpp"
#include "dse/models/diffusion_policy.hpp"
#include "dse/persistence/policy_file.hpp"
#include "dse/pipeline/config_text.hpp"

namespace dse {

class ModelCache {
 public:
  ModelCache() = default;
  explicit ModelCache(std::filesystem::path directory, std::ostream* log = nullptr)
      : directory_(std::move(directory)), log_(log) {}

  [[nodiscard]] bool enabled() const { return !directory_.empty(); }
  [[nodiscard]] const std::filesystem::path& directory() const { return directory_; }
  [[nodiscard]] long hits() const { return hits_; }
  [[nodiscard]] long misses() const { return misses_; }

  // The path of the entry's policy file.
  [[nodiscard]] std::filesystem::path entryPath(std::string_view name, const ConfigText& config) const {
    std::string label(name);
    for (char& c : label)
      if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-')) c = '_';
    return directory_ / (label + "-" + config.fingerprintHex() + ".dsepol");
  }

  // The cached policy of `config`, or train() -> DiffusionPolicy<M>, stored before it is returned.
  // IoError if the directory cannot be created or written.
  template <PersistentModel M, class Train>
  requires std::same_as<std::invoke_result_t<Train&>, DiffusionPolicy<M>> DiffusionPolicy<M> getOrTrain(
      std::string_view name, const ConfigText& config, Train&& train) {
    if (std::optional<DiffusionPolicy<M>> hit = find<M>(name, config)) return std::move(*hit);
    DiffusionPolicy<M> policy = train();
    store(name, config, policy);
    return policy;
  }

  // The cached policy of `config` (a hit), or nothing (a miss, reported on the log when an entry
  // was there but unusable). A disabled cache always misses.
  template <PersistentModel M>
  [[nodiscard]] std::optional<DiffusionPolicy<M>> find(std::string_view name, const ConfigText& config) {
    if (enabled()) {
      const std::filesystem::path policy_path = entryPath(name, config);
      const std::filesystem::path config_path = configPath(policy_path);
      if (std::filesystem::exists(policy_path) && std::filesystem::exists(config_path)) {
        try {
          if (readFile(config_path) == config.text()) {
            DiffusionPolicy<M> policy = loadPolicy<M>(policy_path);
            ++hits_;
            if (log_) *log_ << "cache: " << name << " <- " << policy_path.string() << "\n";
            return policy;
          }
          if (log_) *log_ << "cache: " << config_path.string() << " holds another configuration; retraining\n";
        } catch (const Error& e) {
          if (log_) *log_ << "cache: " << policy_path.string() << " is unusable (" << e.what() << "); retraining\n";
        }
      }
    }
    ++misses_;
    return std::nullopt;
  }

  // Stores `policy` as the entry of `config` (nothing when disabled). IoError as getOrTrain.
  template <PersistentModel M>
  void store(std::string_view name, const ConfigText& config, const DiffusionPolicy<M>& policy) {
    if (!enabled()) return;
    const std::filesystem::path policy_path = entryPath(name, config);
    std::error_code ec;
    std::filesystem::create_directories(directory_, ec);
    if (ec) throw IoError(formatMessage("ModelCache: cannot create ", directory_.string(), ": ", ec.message()));
    savePolicy(policy, policy_path);
    writeFileAtomically(configPath(policy_path), config.text());
    if (log_) *log_ << "cache: " << name << " -> " << policy_path.string() << "\n";
  }

 private:
  static std::filesystem::path configPath(std::filesystem::path policy_path) {
    return policy_path.replace_extension(".config");
  }

  std::filesystem::path directory_;
  std::ostream* log_ = nullptr;
  long hits_ = 0, misses_ = 0;
};

}  // namespace dse
