// Bindings of the simulation's kinematic dynamics (dynamics.hpp). swarmfly/sim/world.py checks
// shapes; the kernel checks values (finite commands, tau > 0) before it changes anything.
#include "swarmfly/dynamics.hpp"

#include <pybind11/numpy.h>

#include <string>

#include "bindings.hpp"

namespace swarmfly::py_bindings {

namespace {
using CArray = py::array_t<double, py::array::c_style | py::array::forcecast>;

CArray copy_of(const CArray& a, py::ssize_t size, const char* field) {
  if (a.size() != size)
    throw std::invalid_argument(std::string(field) + ": must have " + std::to_string(size) +
                                " entries, got " + std::to_string(a.size()));
  CArray out(std::vector<py::ssize_t>(a.shape(), a.shape() + a.ndim()));
  std::copy(a.data(), a.data() + size, out.mutable_data());
  return out;
}
}  // namespace

void bind_dynamics(py::module_& m) {
  py::class_<DynamicsParams>(m, "DynamicsParams")
      .def(py::init<>())
      .def_readwrite("v_max", &DynamicsParams::v_max)
      .def_readwrite("a_max", &DynamicsParams::a_max)
      .def_readwrite("heading_rate_max", &DynamicsParams::heading_rate_max)
      .def_readwrite("substeps", &DynamicsParams::substeps)
      .def_readwrite("gust_sigma", &DynamicsParams::gust_sigma)
      .def_readwrite("gust_tau", &DynamicsParams::gust_tau)
      .def("validate", &DynamicsParams::validate);

  m.def(
      "step_dynamics",
      [](const DynamicsParams& prm, double dt, const CArray& v_cmd, const CArray& heading_cmd,
         const CArray& tau, const py::object& gust_noise, const CArray& p, const CArray& v,
         const CArray& u, const CArray& gust, const CArray& heading) {
        prm.validate();
        const py::ssize_t n = heading.size();
        CArray p2 = copy_of(p, 2 * n, "p"), v2 = copy_of(v, 2 * n, "v"),
               u2 = copy_of(u, 2 * n, "u"), g2 = copy_of(gust, 2 * n, "gust"),
               h2 = copy_of(heading, n, "heading");
        CArray acc(std::vector<py::ssize_t>(p.shape(), p.shape() + p.ndim()));
        if (v_cmd.size() != 2 * n) throw std::invalid_argument("v_cmd: must have shape (n, 2)");
        if (heading_cmd.size() != n)
          throw std::invalid_argument("heading_cmd: must have shape (n,)");
        if (tau.size() != n) throw std::invalid_argument("tau: must have shape (n,)");
        CArray noise;
        const double* noise_ptr = nullptr;
        if (!gust_noise.is_none()) {
          noise = gust_noise.cast<CArray>();
          if (noise.size() != 2 * n * prm.substeps)
            throw std::invalid_argument("gust_noise: must have shape (substeps, n, 2)");
          noise_ptr = noise.data();
        }
        DynamicsState s{p2.mutable_data(), v2.mutable_data(), u2.mutable_data(),
                        g2.mutable_data(), h2.mutable_data(), acc.mutable_data()};
        {
          py::gil_scoped_release release;
          step_dynamics(prm, static_cast<std::size_t>(n), dt, v_cmd.data(), heading_cmd.data(),
                        tau.data(), noise_ptr, s);
        }
        return py::make_tuple(p2, v2, u2, g2, h2, acc);
      },
      py::arg("params"), py::arg("dt"), py::arg("v_cmd"), py::arg("heading_cmd"), py::arg("tau"),
      py::arg("gust_noise"), py::arg("p"), py::arg("v"), py::arg("u"), py::arg("gust"),
      py::arg("heading"),
      "One period of the kinematic dynamics of n UAVs; returns new (p, v, u, gust, heading, "
      "acc_mean) arrays (see swarmfly.sim.World.step).");
}

}  // namespace swarmfly::py_bindings
