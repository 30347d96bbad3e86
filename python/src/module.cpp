// dse._dse: the extension module of the Python package dse. This file holds the module itself and
// the mapping of dse's exceptions; the parts are registered by bindings.hpp's functions: chains,
// FK features and MMD-FK in kinematics_bindings.cpp, datasets, the normaliser, the temporal basis
// and the noise schedule in data_bindings.cpp, policies in policy_bindings.cpp, the weight search
// in search_bindings.cpp and the viewer in view_bindings.cpp.
#include <exception>
#include <string>

#include "bindings.hpp"

namespace dse_python {

// ---- Errors ----------------------------------------------------------------------------------
// One Python class per C++ type, in the same hierarchy under dse.Error, each also deriving from
// the built-in exception a Python caller would test for (ValueError, OSError, ArithmeticError).
void bindErrors(py::module_& m) {
  const auto make = [&](const char* name, const char* doc, py::tuple bases) {
    const std::string qualified = std::string("dse.") + name;
    PyObject* type = PyErr_NewExceptionWithDoc(qualified.c_str(), doc, bases.ptr(), nullptr);
    if (!type) throw py::error_already_set();
    m.add_object(name, py::handle(type));  // the module keeps the reference for the interpreter's life
    return type;
  };
  static PyObject* error = make("Error", "Base of every error dse raises; str(e) is the C++ message.",
                                py::make_tuple(py::handle(PyExc_Exception)));
  static PyObject* invalid = make("InvalidArgument", "An argument is outside its documented domain.",
                                  py::make_tuple(py::handle(error), py::handle(PyExc_ValueError)));
  static PyObject* mismatch =
      make("DimensionMismatch", "Sizes or shapes of arguments disagree.", py::make_tuple(py::handle(invalid)));
  static PyObject* parse = make("ParseError",
                                "A file or string is not the format it claims to be (the message names "
                                "the file and the field).",
                                py::make_tuple(py::handle(error), py::handle(PyExc_ValueError)));
  static PyObject* io = make("IoError", "The operating system refused a read or a write.",
                             py::make_tuple(py::handle(error), py::handle(PyExc_OSError)));
  static PyObject* numerical = make("NumericalError", "A computation produced a non-finite value.",
                                    py::make_tuple(py::handle(error), py::handle(PyExc_ArithmeticError)));
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const dse::DimensionMismatch& e) {  // most derived first
      PyErr_SetString(mismatch, e.what());
    } catch (const dse::InvalidArgument& e) {
      PyErr_SetString(invalid, e.what());
    } catch (const dse::ParseError& e) {
      PyErr_SetString(parse, e.what());
    } catch (const dse::IoError& e) {
      PyErr_SetString(io, e.what());
    } catch (const dse::NumericalError& e) {
      PyErr_SetString(numerical, e.what());
    } catch (const dse::Error& e) {
      PyErr_SetString(error, e.what());
    }
  });
}

}  // namespace dse_python

PYBIND11_MODULE(_dse, m) {
  m.doc() = "dse's C++ core (the extension behind the Python package dse; import dse, not dse._dse).";
  m.attr("__version__") = DSE_VERSION_TEXT;
  dse_python::bindErrors(m);
  dse_python::bindKinematics(m);
  dse_python::bindMmd(m);
  dse_python::bindData(m);
  dse_python::bindPolicies(m);
  dse_python::bindSearch(m);
  dse_python::bindView(m);
}
