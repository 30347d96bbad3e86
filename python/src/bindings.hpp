#pragma once
// What the translation units of the extension dse._dse share: the registration function of each
// part and the types more than one part names.

#include <pybind11/pybind11.h>

#include <memory>

#include "dse/core.hpp"

namespace dse_python {

namespace py = pybind11;

// Python's Chain holds its SerialChain through a shared_ptr, so objects that refer to a chain
// (MmdFk, ComposedMmdObjective) keep it alive.
using Chain = dse::SerialChain<double>;
using ChainPtr = std::shared_ptr<Chain>;

// The policy type of the pipeline: the reference MLP in float32 with its schedule, normaliser,
// temporal basis and trajectory shape.
using Policy = dse::DiffusionPolicy<dse::MlpDenoiser<float>>;  // = dse::PipelinePolicy

void bindErrors(py::module_& m);      // module.cpp
void bindKinematics(py::module_& m);  // kinematics_bindings.cpp
void bindMmd(py::module_& m);         // kinematics_bindings.cpp
void bindData(py::module_& m);        // data_bindings.cpp
void bindPolicies(py::module_& m);    // policy_bindings.cpp
void bindSearch(py::module_& m);      // search_bindings.cpp
void bindView(py::module_& m);        // view_bindings.cpp

}  // namespace dse_python
