// Policies in Python: sampling plans and noise tapes, the pipeline's policy (the reference MLP with
// its schedule, normaliser, basis and shape) and the DiT's (one class template for both), composed
// policies, their files, and training.
//
// A policy samples as the pipeline does (dse/pipeline/few_shot_sampling.hpp): observations are
// normalised in double and rounded to float; the sampler runs in float on a NoiseTape drawn from
// the seed; the model-space samples are decoded by the basis and denormalised in double.
#include <pybind11/eigen.h>
#include <pybind11/functional.h>
#include <pybind11/stl.h>
#include <pybind11/stl/filesystem.h>

#include <algorithm>
#include <cstdio>
#include <exception>
#include <memory>
#include <mutex>
#include <optional>
#include <sstream>
#include <string>
#include <string_view>
#include <vector>

#include "bindings.hpp"
#include "dse/core.hpp"
#include "dse/pipeline.hpp"
#include "kind_names.hpp"
#include "numpy_batch.hpp"

namespace dse_python {
namespace {

using dse::Batch;
using dse::Index;

// The plan the pipeline samples with: DDPM over every training step (inference_steps = 0) or
// DDIM (eta 0) over `inference_steps` trailing steps, x0 clipped to +-clip (0: off).
dse::SamplingPlan pipelinePlan(const dse::BetaSchedule& schedule, int inference_steps, double clip) {
  if (!(clip >= 0.0) || !std::isfinite(clip))
    throw dse::InvalidArgument(dse::formatMessage("sampling plan: clip = ", clip, " is not >= 0"));
  if (inference_steps < 0)
    throw dse::InvalidArgument(dse::formatMessage("sampling plan: inference_steps = ", inference_steps, " < 0"));
  const dse::SampleClipping clipping{.enabled = clip > 0.0, .lower = -clip, .upper = clip};
  if (inference_steps == 0) return dse::makeDdpmPlan(schedule, {.clip = clipping});
  return dse::makeDdimPlan(
      schedule, {.num_inference_steps = inference_steps, .spacing = dse::TimestepSpacing::kTrailing, .clip = clipping});
}

// Joint trajectories (count x horizon * dof) of `model` conditioned on joint-space observations,
// sampled by `sampler` (whose buffers a later call reuses).
template <class Model>
Batch<double> sampleJoints(const Model& model, dse::Sampler<Model>& sampler, const dse::Normalizer& normalizer,
                           const dse::TemporalBasis& basis, Index horizon, Index dof,
                           dse::ConstBatchRef<double> observations, std::uint64_t seed, Batch<float>* actions) {
  const Index count = observations.rows();
  Batch<float> obs;
  if (model.observationDim() > 0) {
    Batch<double> normalized = observations;
    normalizer.normalize<double>(normalized);
    obs = normalized.cast<float>();
  }
  const dse::NoiseTape<float> tape(sampler.plan(), count, model.actionDim(), seed);
  Batch<float> out(count, model.actionDim());
  sampler.sample(model, tape, obs, out);
  Batch<double> coefficients = out.cast<double>();
  Batch<double> joints(count, horizon * dof);
  basis.decode<double>(coefficients, joints);
  normalizer.denormalize<double>(joints);
  if (actions) *actions = std::move(out);
  return joints;
}

// The same with a Sampler of `plan` made for this call.
template <class Model>
Batch<double> sampleJoints(const Model& model, const dse::Normalizer& normalizer, const dse::TemporalBasis& basis,
                           Index horizon, Index dof, dse::ConstBatchRef<double> observations,
                           const dse::SamplingPlan& plan, std::uint64_t seed, Batch<float>* actions) {
  dse::Sampler<Model> sampler(plan);
  return sampleJoints(model, sampler, normalizer, basis, horizon, dof, observations, seed, actions);
}

// Validated observations of `dof` joints as a batch; single: one (dof,) vector was given.
Batch<double> observationBatch(const Array<double>& observations, Index dof, bool* single) {
  return viewConfigurations(observations, dof, "sample observations", single);
}

py::object samplesFor(Batch<double> joints, Index horizon, Index dof, bool single) {
  const py::ssize_t count = joints.rows();
  if (single) return ownedArray(std::move(joints), {horizon, dof});
  return ownedArray(std::move(joints), {count, horizon, dof});
}

// ---- Composed policies -----------------------------------------------------------------------

using ComposedPolicy = dse::ComposedPolicy<dse::MlpDenoiser<float>>;

ComposedPolicy makeComposed(std::vector<Policy> members, const Array<double>& weights,
                            std::optional<std::vector<std::string>> names) {
  ComposedPolicy c;
  c.members = std::move(members);
  c.weights = toVector(weights, "ComposedPolicy weights");
  if (names) {
    c.names = std::move(*names);
  } else {
    for (std::size_t i = 0; i < c.members.size(); ++i) c.names.push_back(dse::formatMessage("member", i));
  }
  if (c.names.size() != c.members.size())
    throw dse::DimensionMismatch(
        dse::formatMessage("ComposedPolicy: ", c.names.size(), " names for ", c.members.size(), " members"));
  for (std::size_t i = 0; i < c.names.size(); ++i)
    if (c.names[i].empty() || c.names[i].find_first_of("\n\r") != std::string::npos)
      throw dse::InvalidArgument(dse::formatMessage("ComposedPolicy: member ", i, " has an empty or multi-line name"));
  (void)c.composition();
  return c;
}

// A composed policy as Python holds it. Its members and weights are read-only from Python, so the
// composition is built once (the fused network on the first fused call), and each sampling plan's
// Sampler is kept for the next call: a call then copies no member and reuses the sampler's buffers
// (a batch-1 call is otherwise dominated by copying the members). A call that finds the plan's
// sampler busy (another Python thread, the GIL released) samples with a Sampler of its own; the
// samples are the same either way.
class CachedComposedPolicy {
 public:
  using Unfused = dse::DynamicComposition<float>;
  using Fused = dse::FusedMlpComposition<float>;
  using FusedHalf = dse::FusedMlpComposition<float, Eigen::half>;
  using FusedBf16 = dse::FusedMlpComposition<float, Eigen::bfloat16>;

  explicit CachedComposedPolicy(ComposedPolicy policy) : policy_(std::move(policy)), unfused_(policy_.composition()) {}

  [[nodiscard]] const ComposedPolicy& policy() const { return policy_; }

  // Joint trajectories of the composition for `obs` (count x dof); see Policy.sample. fused: the
  // members evaluated as one network (dse/models/fused_mlp_composition.hpp), the same function to
  // rounding, faster at small batches; half_weights: that network's weights stored in half
  // precision (a batch-1 call streams half the bytes); bf16_products: its products in bfloat16.
  Batch<double> sample(dse::ConstBatchRef<double> obs, std::uint64_t seed, int inference_steps, double clip, bool fused,
                       bool half_weights, bool bf16_products) {
    if (!fused) return sampleWith(unfused_, unfused_slots_, obs, seed, inference_steps, clip);
    if (half_weights) return sampleWith(builtOnce(fused_half_), fused_half_slots_, obs, seed, inference_steps, clip);
    if (bf16_products) return sampleWith(builtOnce(fused_bf16_), fused_bf16_slots_, obs, seed, inference_steps, clip);
    return sampleWith(builtOnce(fused_), fused_slots_, obs, seed, inference_steps, clip);
  }

 private:
  // The fused network of the policy's members, built on the first call that needs it.
  template <class Stored>
  const dse::FusedMlpComposition<float, Stored>& builtOnce(
      std::optional<dse::FusedMlpComposition<float, Stored>>& network) {
    std::lock_guard lock(slots_mutex_);
    if (!network) network.emplace(policy_.fusedComposition<Stored>());
    return *network;
  }

  template <class Composition>
  struct Slot {
    int inference_steps;
    double clip;
    std::unique_ptr<dse::Sampler<Composition>> sampler;
    std::mutex busy;
  };
  template <class Composition>
  using Slots = std::vector<std::unique_ptr<Slot<Composition>>>;  // stable addresses beyond the lookup's lock

  template <class Composition>
  Batch<double> sampleWith(const Composition& composition, Slots<Composition>& slots, dse::ConstBatchRef<double> obs,
                           std::uint64_t seed, int inference_steps, double clip) {
    const Policy& first = policy_.members.front();
    Slot<Composition>& slot = slotFor(slots, inference_steps, clip);
    const auto run = [&](dse::Sampler<Composition>& sampler) {
      return sampleJoints(composition, sampler, first.normalizer(), first.basis(), first.horizon(), first.dof(), obs,
                          seed, nullptr);
    };
    std::unique_lock lock(slot.busy, std::try_to_lock);
    if (lock.owns_lock()) return run(*slot.sampler);
    dse::Sampler<Composition> own(slot.sampler->plan());
    return run(own);
  }

  template <class Composition>
  Slot<Composition>& slotFor(Slots<Composition>& slots, int inference_steps, double clip) {
    std::lock_guard lock(slots_mutex_);
    for (const auto& s : slots)
      if (s->inference_steps == inference_steps && s->clip == clip) return *s;
    auto slot = std::make_unique<Slot<Composition>>();
    slot->inference_steps = inference_steps;
    slot->clip = clip;
    slot->sampler = std::make_unique<dse::Sampler<Composition>>(
        pipelinePlan(policy_.members.front().schedule(), inference_steps, clip));
    return *slots.emplace_back(std::move(slot));
  }

  ComposedPolicy policy_;
  Unfused unfused_;
  std::optional<Fused> fused_;
  std::optional<FusedHalf> fused_half_;
  std::optional<FusedBf16> fused_bf16_;
  std::mutex slots_mutex_;  // guards the slot lists and the fused networks' construction
  Slots<Unfused> unfused_slots_;
  Slots<Fused> fused_slots_;
  Slots<FusedHalf> fused_half_slots_;
  Slots<FusedBf16> fused_bf16_slots_;
};

// ---- Policies of any model -------------------------------------------------------------------

// An architecture as a dict {field: value}, in the order of Architecture::kFieldNames.
template <class Architecture>
py::dict architectureDict(const Architecture& a) {
  const std::vector<std::int64_t> values = a.hyperParameters();
  py::dict d;
  for (std::size_t i = 0; i < Architecture::kFieldNames.size(); ++i) {
    const std::string_view name = Architecture::kFieldNames[i];
    d[py::str(name.data(), name.size())] = values[i];
  }
  return d;
}

// "horizon, dof, ...": the fields of an architecture dict, for messages and docstrings.
template <class Architecture>
std::string fieldList() {
  std::string out;
  for (const std::string_view name : Architecture::kFieldNames)
    out += dse::formatMessage(out.empty() ? "" : ", ", name);
  return out;
}

// The inverse of architectureDict. InvalidArgument naming the key for an unknown or missing key or
// a value that is not an integer; fromHyperParameters' InvalidArgument for an invalid value.
template <class Architecture>
Architecture architectureFromDict(const py::dict& d, const std::string& who) {
  constexpr auto& names = Architecture::kFieldNames;
  for (const auto& item : d) {
    const std::string key = py::str(item.first);
    if (std::find(names.begin(), names.end(), key) == names.end())
      throw dse::InvalidArgument(dse::formatMessage(who, ": unknown architecture key '", key, "' (", Architecture::kTag,
                                                    " has ", fieldList<Architecture>(), ")"));
  }
  std::vector<std::int64_t> values;
  for (const std::string_view name : names) {
    const py::str key(name.data(), name.size());
    if (!d.contains(key))
      throw dse::InvalidArgument(dse::formatMessage(who, ": the architecture has no '", name, "' (", Architecture::kTag,
                                                    " needs ", fieldList<Architecture>(), ")"));
    try {
      values.push_back(d[key].cast<std::int64_t>());
    } catch (const py::cast_error&) {
      throw dse::InvalidArgument(dse::formatMessage(who, ": architecture '", name,
                                                    "' = ", std::string(py::repr(d[key])), " is not an integer"));
    }
  }
  return Architecture::fromHyperParameters(values);
}

const char* kSampleDoc =
    "Trajectories conditioned on initial configurations: observations (count, dof) give (count, horizon, dof), one "
    "(dof,) configuration gives (horizon, dof) [rad]. Deterministic in seed (the noise tape's). inference_steps: "
    "DDIM (eta 0) over that many trailing steps, 0 for DDPM over every training step; clip: x0 clipped to +-clip in "
    "the model's units (standardised coefficients; 0: off). The defaults are the pipeline's.";

const std::string kComposedSampleDoc =
    std::string(kSampleDoc) +
    " fused: evaluate the members as one network (the same function to float "
    "rounding, not the same bits; faster at small batches, e.g. replanning); the "
    "default evaluates them one by one, as the pipeline's search does. "
    "half_weights (with fused): that network's weights stored in half precision, "
    "the sums in float (about 1.8x as fast at batch 1, which streams the weights; "
    "plans within a few 1e-4 rad of float's); InvalidArgument without fused or "
    "for a weight beyond half's range. bf16_products (with fused): that network's "
    "products taken in bfloat16, weights and activations rounded to bfloat16, the "
    "sums in float (about 1.7x as fast at batch 50 and 2-3x at batch 1 on CPUs "
    "with AVX512_BF16; plans within a few 1e-3 rad of float's, docs/performance.md); "
    "InvalidArgument without fused or with half_weights.";

// What differs between the Python classes of DiffusionPolicy<Model>: the name and the docstrings.
struct PolicyClassDocs {
  const char* name;             // the Python class, e.g. "Policy"
  const char* doc;              // the class' docstring
  const char* parameter_order;  // the flat parameter vector's layout, for from_parameters
};

// The Python class of DiffusionPolicy<Model>: files, construction from an architecture dict and a
// flat parameter vector, the policy's parts, sampling and the network itself. One definition for
// every model, so that the classes cannot drift apart.
template <class Model>
void bindPolicyClass(py::module_& m, const PolicyClassDocs& docs) {
  using P = dse::DiffusionPolicy<Model>;
  using Architecture = typename Model::Architecture;
  const std::string name = docs.name;
  const std::string fields = fieldList<Architecture>();
  const std::string from_parameters_doc = "A policy from an architecture dict (" + fields +
                                          ") and the flat float32 parameters in dse's order: " + docs.parameter_order +
                                          ". Basis None: the identity.";
  const std::string architecture_doc = dse::formatMessage("dict of ", fields, ".");
  py::class_<P>(m, docs.name, docs.doc)
      .def_static(
          "load", [](const std::filesystem::path& path) { return dse::loadPolicy<Model>(path); }, py::arg("path"),
          "Reads a .dsepol file; dse.IoError if unreadable, dse.ParseError naming the file and field otherwise.")
      .def(
          "save", [](const P& p, const std::filesystem::path& path) { dse::savePolicy(p, path); }, py::arg("path"),
          "Writes the policy file atomically.")
      .def_static(
          "from_parameters",
          [name](const py::dict& architecture, const Array<float>& parameters, const dse::BetaSchedule& schedule,
                 const dse::Normalizer& normalizer, Index horizon, Index dof, std::optional<dse::TemporalBasis> basis) {
            Model model(architectureFromDict<Architecture>(architecture, name + ".from_parameters"));
            if (parameters.ndim() != 1)
              throw dse::DimensionMismatch(name + ".from_parameters: parameters must be one flat float32 vector");
            model.setParameters(Eigen::Map<const Eigen::VectorXf>(parameters.data(), parameters.shape(0)));
            return P(std::move(model), schedule, normalizer, horizon, dof, basis.value_or(dse::TemporalBasis{}));
          },
          py::arg("architecture"), py::arg("parameters"), py::arg("schedule"), py::arg("normalizer"),
          py::arg("horizon"), py::arg("dof"), py::arg("basis") = py::none(), from_parameters_doc.c_str())
      .def_property_readonly("horizon", &P::horizon)
      .def_property_readonly("dof", &P::dof)
      .def_property_readonly("action_dim", &P::actionDim, "K * dof: the model's action entries.")
      .def_property_readonly("observation_dim", &P::observationDim)
      .def_property_readonly("num_train_steps", &P::numTrainSteps, "T of the schedule.")
      .def_property_readonly("schedule", &P::schedule)
      .def_property_readonly("normalizer", &P::normalizer)
      .def_property_readonly("basis", &P::basis)
      .def_property_readonly(
          "architecture", [](const P& p) { return architectureDict(p.model().architecture()); },
          architecture_doc.c_str())
      .def_property_readonly(
          "parameters",
          [](const P& p) {
            Eigen::VectorXf v = p.model().parameters();
            const auto n = static_cast<py::ssize_t>(v.size());
            return ownedArray(std::move(v), {n});
          },
          "The flat float32 parameter vector (a copy), in dse's order (see from_parameters).")
      .def(
          "sample",
          [](const P& p, const Array<double>& observations, std::uint64_t seed, int inference_steps, double clip) {
            bool single = false;
            const Batch<double> obs = observationBatch(observations, p.dof(), &single);
            const dse::SamplingPlan plan = pipelinePlan(p.schedule(), inference_steps, clip);
            Batch<double> joints;
            {
              py::gil_scoped_release release;
              joints = sampleJoints(p, p.normalizer(), p.basis(), p.horizon(), p.dof(), obs, plan, seed, nullptr);
            }
            return samplesFor(std::move(joints), p.horizon(), p.dof(), single);
          },
          py::arg("observations"), py::kw_only(), py::arg("seed") = 0, py::arg("inference_steps") = 10,
          py::arg("clip") = 4.0, kSampleDoc)
      .def(
          "sample_actions",
          [](const P& p, const Array<double>& observations, std::uint64_t seed, int inference_steps, double clip) {
            bool single = false;
            const Batch<double> obs = observationBatch(observations, p.dof(), &single);
            const dse::SamplingPlan plan = pipelinePlan(p.schedule(), inference_steps, clip);
            Batch<float> actions;
            {
              py::gil_scoped_release release;
              (void)sampleJoints(p, p.normalizer(), p.basis(), p.horizon(), p.dof(), obs, plan, seed, &actions);
            }
            const py::ssize_t rows = actions.rows(), cols = actions.cols();
            return ownedArray(std::move(actions), {rows, cols});
          },
          py::arg("observations"), py::kw_only(), py::arg("seed") = 0, py::arg("inference_steps") = 10,
          py::arg("clip") = 4.0,
          "As sample, the model-space result before decoding: (count, action_dim) float32 (normalised, standardised "
          "basis coefficients, coefficient-major).")
      .def(
          "predict_noise",
          [](const P& p, const Array<float>& actions, int t, const Array<float>& observations) {
            const auto a = viewRows(actions, 1, "predict_noise actions");
            const auto o = viewRows(observations, 1, "predict_noise observations");
            Batch<float> eps(a.rows(), p.actionDim());
            typename P::Workspace ws;
            p.predictNoise(a, t, o, eps, ws);
            const py::ssize_t rows = eps.rows(), cols = eps.cols();
            return ownedArray(std::move(eps), {rows, cols});
          },
          py::arg("actions"), py::arg("t"), py::arg("observations"),
          "The network itself: eps(a_t, t, obs) for model-space float32 actions (B, action_dim) and normalised "
          "observations (B, observation_dim).")
      .def("__repr__", [name](const P& p) {
        std::ostringstream out;
        out << "dse." << name << "(" << p.model().architecture() << ", horizon " << p.horizon() << ", dof " << p.dof()
            << ", " << p.basis().describe() << ", T " << p.numTrainSteps() << ")";
        return out.str();
      });
}

}  // namespace

void bindPolicies(py::module_& m) {
  py::class_<dse::DenoisingStep>(m, "DenoisingStep",
                                 "One reverse step: x0 = (x - sqrt(1 - alpha_bar) eps) / sqrt(alpha_bar), clipped; "
                                 "x_prev = coef_x0 x0 + coef_x x + coef_eps eps + sigma z.")
      .def_readonly("t", &dse::DenoisingStep::t)
      .def_readonly("t_prev", &dse::DenoisingStep::t_prev)
      .def_readonly("alpha_bar", &dse::DenoisingStep::alpha_bar)
      .def_readonly("alpha_bar_prev", &dse::DenoisingStep::alpha_bar_prev)
      .def_readonly("coef_x0", &dse::DenoisingStep::coef_x0)
      .def_readonly("coef_x", &dse::DenoisingStep::coef_x)
      .def_readonly("coef_eps", &dse::DenoisingStep::coef_eps)
      .def_readonly("sigma", &dse::DenoisingStep::sigma)
      .def_property_readonly("is_stochastic", &dse::DenoisingStep::isStochastic);
  py::class_<dse::SamplingPlan>(m, "SamplingPlan", "The steps of a DDPM or DDIM sampler.")
      .def_readonly("steps", &dse::SamplingPlan::steps)
      .def_readonly("num_train_steps", &dse::SamplingPlan::num_train_steps)
      .def_property_readonly(
          "clip",
          [](const dse::SamplingPlan& p) -> std::optional<std::pair<double, double>> {
            if (!p.clip.enabled) return std::nullopt;
            return std::pair{p.clip.lower, p.clip.upper};
          },
          "(lower, upper) of the x0 clipping, or None.");
  m.def("sampling_plan", &pipelinePlan, py::arg("schedule"), py::kw_only(), py::arg("inference_steps") = 10,
        py::arg("clip") = 4.0, "The plan Policy.sample uses for these arguments.");

  py::class_<dse::NoiseTape<float>>(m, "NoiseTape",
                                    "The noise of one sampling run (x_T and every stochastic step's z), drawn from a "
                                    "seed: row i comes from its own stream, so rows do not depend on the count.")
      .def(py::init([](const dse::SamplingPlan& plan, Index rows, Index cols, std::uint64_t seed) {
             return dse::NoiseTape<float>(plan, rows, cols, seed);
           }),
           py::arg("plan"), py::arg("rows"), py::arg("cols"), py::arg("seed"))
      .def_property_readonly(
          "initial",
          [](const dse::NoiseTape<float>& t) {
            return Array<float>({t.rows(), t.cols()}, t.initial().data());
          },
          "x_T (rows, cols), float32 (a copy).")
      .def(
          "step_noise",
          [](const dse::NoiseTape<float>& t, Index k) -> std::optional<Array<float>> {
            if (!t.hasStepNoise(k)) return std::nullopt;
            return Array<float>({t.rows(), t.cols()}, t.stepNoise(k).data());
          },
          py::arg("k"), "z_k (rows, cols) of plan step k, or None for a deterministic step.")
      .def_property_readonly("rows", &dse::NoiseTape<float>::rows)
      .def_property_readonly("cols", &dse::NoiseTape<float>::cols);

  bindPolicyClass<dse::MlpDenoiser<float>>(
      m,
      {.name = "Policy",
       .doc = "A trained diffusion policy: the reference MLP (float32) with its noise schedule, normaliser, temporal "
              "basis and trajectory shape, conditioned on the initial configuration.",
       .parameter_order = "per linear layer W (out x in, row-major, = torch's Linear.weight) then b"});
  bindPolicyClass<dse::DitDenoiser<float>>(
      m, {.name = "DitPolicy",
          .doc = "A trained diffusion policy over the DiT denoiser (float32; dse/models/dit_denoiser.hpp) with its "
                 "noise schedule, normaliser, temporal basis and trajectory shape, conditioned on the initial "
                 "configuration. Its tokens are the basis' K coefficients of dof entries, so the architecture's "
                 "horizon is K (the policy's horizon with the identity basis).",
          .parameter_order =
              "every W (out x in, row-major, = torch's Linear.weight) then its b, in the order of "
              "dse.torch_modules.DitDenoiser.parameters(): x_embedder, t_embedder.0, t_embedder.2, o_embedder (no "
              "bias), per block attn.qkv, attn.proj, mlp.fc1, mlp.fc2, adaLN_modulation.1, then final_layer.linear, "
              "final_layer.adaLN_modulation.1"});

  py::class_<CachedComposedPolicy>(m, "ComposedPolicy",
                                   "Policies sampled together through the weighted sum of their noise predictions "
                                   "(weights on the simplex); all members share one normaliser, basis and schedule.")
      .def(py::init([](std::vector<Policy> members, const Array<double>& weights,
                       std::optional<std::vector<std::string>> names) {
             return std::make_unique<CachedComposedPolicy>(makeComposed(std::move(members), weights, std::move(names)));
           }),
           py::arg("members"), py::arg("weights"), py::arg("names") = py::none(),
           "members: a list of Policy; weights: one per member, >= 0, summing to one; names default to member<i>.")
      .def_static(
          "load",
          [](const std::filesystem::path& path) {
            return std::make_unique<CachedComposedPolicy>(dse::loadComposedPolicy<dse::MlpDenoiser<float>>(path));
          },
          py::arg("path"),
          "Reads a composed-policy manifest and its member files (dse.ParseError naming file, line and field).")
      .def(
          "save",
          [](const CachedComposedPolicy& c, const std::filesystem::path& path) {
            dse::saveComposedPolicy<dse::MlpDenoiser<float>>(c.policy(), path);
          },
          py::arg("path"), "Writes <stem>.member<i>.dsepol beside `path`, then the manifest, each atomically.")
      .def_property_readonly("names", [](const CachedComposedPolicy& c) { return c.policy().names; })
      .def_property_readonly("members", [](const CachedComposedPolicy& c) { return c.policy().members; })
      .def_property_readonly("weights", [](const CachedComposedPolicy& c) { return copyVector(c.policy().weights); })
      .def_property_readonly("horizon",
                             [](const CachedComposedPolicy& c) { return c.policy().members.front().horizon(); })
      .def_property_readonly("dof", [](const CachedComposedPolicy& c) { return c.policy().members.front().dof(); })
      .def(
          "sample",
          [](CachedComposedPolicy& c, const Array<double>& observations, std::uint64_t seed, int inference_steps,
             double clip, bool fused, bool half_weights, bool bf16_products) {
            if (half_weights && !fused)
              throw dse::InvalidArgument("ComposedPolicy.sample: half_weights=True needs fused=True");
            if (bf16_products && !fused)
              throw dse::InvalidArgument("ComposedPolicy.sample: bf16_products=True needs fused=True");
            if (bf16_products && half_weights)
              throw dse::InvalidArgument("ComposedPolicy.sample: half_weights and bf16_products exclude each other");
            const Policy& first = c.policy().members.front();
            bool single = false;
            const Batch<double> obs = observationBatch(observations, first.dof(), &single);
            (void)pipelinePlan(first.schedule(), inference_steps, clip);  // bad arguments fail here, GIL held
            Batch<double> joints;
            {
              py::gil_scoped_release release;
              joints = c.sample(obs, seed, inference_steps, clip, fused, half_weights, bf16_products);
            }
            return samplesFor(std::move(joints), first.horizon(), first.dof(), single);
          },
          py::arg("observations"), py::kw_only(), py::arg("seed") = 0, py::arg("inference_steps") = 10,
          py::arg("clip") = 4.0, py::arg("fused") = false, py::arg("half_weights") = false,
          py::arg("bf16_products") = false, kComposedSampleDoc.c_str())
      .def("__repr__", [](const CachedComposedPolicy& cached) {
        const ComposedPolicy& c = cached.policy();
        std::string out = "dse.ComposedPolicy(";
        for (std::size_t i = 0; i < c.names.size(); ++i)
          out += dse::formatMessage(i ? ", " : "", c.names[i], " ", c.weights[static_cast<Index>(i)]);
        return out + ")";
      });

  py::class_<dse::TrainingProgress>(m, "TrainingProgress", "What train_policy reports to its progress callback.")
      .def_readonly("step", &dse::TrainingProgress::step)
      .def_readonly("total_steps", &dse::TrainingProgress::total_steps)
      .def_readonly("loss", &dse::TrainingProgress::loss, "Of the last minibatch.")
      .def_readonly("smoothed_loss", &dse::TrainingProgress::smoothed_loss)
      .def_readonly("learning_rate", &dse::TrainingProgress::learning_rate)
      .def_readonly("gradient_norm", &dse::TrainingProgress::gradient_norm, "Before clipping.")
      .def_readonly("steps_per_second", &dse::TrainingProgress::steps_per_second)
      .def_readonly("eta_seconds", &dse::TrainingProgress::eta_seconds);

  using Options = dse::PolicyTrainingOptions;
  const Options defaults;
  py::class_<Options>(m, "TrainingOptions", "The recipe of train_policy (the pipeline's defaults).")
      .def(py::init([](const std::string& basis, Index coefficients, double coefficient_floor, Index width, Index depth,
                       Index time_embedding, int steps, Index batch_size, double learning_rate,
                       double min_learning_rate, double warmup_fraction, double clip_norm, double ema_decay,
                       std::uint64_t seed, bool bf16_products) {
             Options o;
             o.basis = basisKind(basis);
             o.coefficients = coefficients;
             o.coefficient_floor = coefficient_floor;
             o.width = width;
             o.depth = depth;
             o.time_embedding = time_embedding;
             o.steps = steps;
             o.batch_size = batch_size;
             o.learning_rate = learning_rate;
             o.min_learning_rate = min_learning_rate;
             o.warmup_fraction = warmup_fraction;
             o.clip_norm = clip_norm;
             o.ema_decay = ema_decay;
             o.seed = seed;
             o.bfloat16_products = bf16_products;
             return o;
           }),
           py::kw_only(), py::arg("basis") = "dct", py::arg("coefficients") = defaults.coefficients,
           py::arg("coefficient_floor") = defaults.coefficient_floor, py::arg("width") = defaults.width,
           py::arg("depth") = defaults.depth, py::arg("time_embedding") = defaults.time_embedding,
           py::arg("steps") = defaults.steps, py::arg("batch_size") = defaults.batch_size,
           py::arg("learning_rate") = defaults.learning_rate, py::arg("min_learning_rate") = defaults.min_learning_rate,
           py::arg("warmup_fraction") = defaults.warmup_fraction, py::arg("clip_norm") = defaults.clip_norm,
           py::arg("ema_decay") = defaults.ema_decay, py::arg("seed") = defaults.seed,
           py::arg("bf16_products") = defaults.bfloat16_products)
      .def_property(
          "basis", [](const Options& o) { return dse::TemporalBasis::kindName(o.basis); },
          [](Options& o, const std::string& kind) { o.basis = basisKind(kind); })
      .def_readwrite("coefficients", &Options::coefficients)
      .def_readwrite("coefficient_floor", &Options::coefficient_floor)
      .def_readwrite("width", &Options::width)
      .def_readwrite("depth", &Options::depth)
      .def_readwrite("time_embedding", &Options::time_embedding)
      .def_readwrite("steps", &Options::steps)
      .def_readwrite("batch_size", &Options::batch_size)
      .def_readwrite("learning_rate", &Options::learning_rate)
      .def_readwrite("min_learning_rate", &Options::min_learning_rate)
      .def_readwrite("warmup_fraction", &Options::warmup_fraction)
      .def_readwrite("clip_norm", &Options::clip_norm)
      .def_readwrite("ema_decay", &Options::ema_decay)
      .def_readwrite("seed", &Options::seed)
      .def_readwrite("bf16_products", &Options::bfloat16_products,
                     "the training's products in bfloat16, sums in float (another, nearby policy)");

  m.def(
      "fit_training_basis",
      [](const Options& options, const dse::Normalizer& normalizer, const dse::TrajectoryDataset& data) {
        return dse::fitTrainingBasis(options, normalizer, data.trajectories(), data.horizon());
      },
      py::arg("options"), py::arg("normalizer"), py::arg("data"),
      "The basis options.basis asks for, standardised on the normalised data (fit it once on all prior data, as the "
      "normaliser).");

  m.def(
      "train_policy",
      [](const dse::TrajectoryDataset& data, const dse::Normalizer& normalizer, const dse::TemporalBasis& basis,
         const dse::BetaSchedule& schedule, const Options& options,
         std::optional<std::function<void(const dse::TrainingProgress&)>> progress, int progress_every) {
        if (!progress) {
          py::gil_scoped_release release;
          return dse::trainPolicy(data, normalizer, basis, schedule, options);
        }
        // The callback runs on the training thread, with the GIL; an exception it raises (e.g.
        // KeyboardInterrupt) ends the training and reaches the caller.
        dse::ProgressCallback report = [callback = *progress](const dse::TrainingProgress& p) {
          py::gil_scoped_acquire acquire;
          callback(p);
        };
        py::gil_scoped_release release;
        return dse::trainPolicy(data, normalizer, basis, schedule, options, std::move(report),
                                progress_every > 0 ? progress_every : std::max(1, options.steps / 100));
      },
      py::arg("data"), py::arg("normalizer"), py::arg("basis"), py::arg("schedule"), py::arg("options"), py::kw_only(),
      py::arg("progress") = py::none(), py::arg("progress_every") = 0,
      "Trains a policy on `data` with the DDPM loss, conditioned on each trajectory's first waypoint; deterministic in "
      "options.seed. progress(TrainingProgress) is called every progress_every steps (0: every 1% of the steps) and "
      "at the end; dse.progress_bar() makes a text bar.");
}

}  // namespace dse_python
