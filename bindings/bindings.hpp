// One bindings file per subsystem, each exposing bind_<subsystem>(m); module.cpp calls them.
// The bindings are thin: the Python package validates shapes and dtypes and holds the
// documentation; C++ validates values and throws std::invalid_argument (-> ValueError).
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <cstddef>
#include <stdexcept>
#include <string>

#include "swarmfly/neighbour_bank.hpp"

namespace swarmfly::py_bindings {
namespace py = pybind11;

/// A C-contiguous NumPy array of T (other dtypes and layouts are converted on the way in).
template <typename T>
using CArr = py::array_t<T, py::array::c_style | py::array::forcecast>;

/// The data of `a`, after checking it holds `expected` entries (ValueError naming `field`), so
/// that a direct call of a binding can never read out of bounds.
template <typename T>
const T* data_of(const CArr<T>& a, const char* field, std::size_t expected) {
  if (static_cast<std::size_t>(a.size()) != expected)
    throw std::invalid_argument(std::string(field) + ": expected " + std::to_string(expected) +
                                " entries, got " + std::to_string(a.size()));
  return a.data();
}

/// A bank's counters as the dict swarmfly.BankStats is built from (NeighbourBank.stats,
/// replay, OnboardStack.bank_stats).
inline py::dict stats_dict(const BankStats& s) {
  py::dict d;
  d["updates"] = s.updates;
  d["created"] = s.created;
  d["gated"] = s.gated;
  d["rejected"] = s.rejected;
  d["late"] = s.late;
  d["dropped"] = s.dropped;
  d["no_track"] = s.no_track;
  return d;
}

void bind_filters(py::module_& m);
void bind_control(py::module_& m);
void bind_mrse(py::module_& m);
void bind_velocity(py::module_& m);
void bind_tuning(py::module_& m);
void bind_stack(py::module_& m);
void bind_dynamics(py::module_& m);
void bind_sim(py::module_& m);

}  // namespace swarmfly::py_bindings
