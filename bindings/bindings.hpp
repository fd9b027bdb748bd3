// One bindings file per subsystem, each exposing bind_<subsystem>(m); module.cpp calls them.
// The bindings are thin: the Python package validates shapes and dtypes and holds the
// documentation; C++ validates values and throws std::invalid_argument (-> ValueError).
#pragma once

#include <pybind11/pybind11.h>

namespace swarmfly::py_bindings {
namespace py = pybind11;

void bind_filters(py::module_& m);
void bind_control(py::module_& m);
void bind_mrse(py::module_& m);
void bind_velocity(py::module_& m);
void bind_tuning(py::module_& m);
void bind_stack(py::module_& m);
void bind_dynamics(py::module_& m);
void bind_sim(py::module_& m);

}  // namespace swarmfly::py_bindings
