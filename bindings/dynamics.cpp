// Bindings of the simulation's kinematic dynamics (dynamics.hpp). swarmfly/sim/world.py checks
// shapes; the kernel checks values (finite commands, tau > 0) before it changes anything.
#include "swarmfly/dynamics.hpp"

#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include <optional>
#include <string>
#include <vector>

#include "bindings.hpp"
#include "swarmfly/check.hpp"

namespace swarmfly::py_bindings {

namespace {
using CArray = py::array_t<double, py::array::c_style | py::array::forcecast>;

/// Throws unless `a` has `size` entries.
void check_size(const CArray& a, py::ssize_t size, const char* field) {
  if (a.size() != size)
    throw std::invalid_argument(std::string(field) + ": must have " + std::to_string(size) +
                                " entries, got " + std::to_string(a.size()));
}
/// A new (uninitialised) array of `a`'s shape.
CArray like(const CArray& a) {
  return CArray(std::vector<py::ssize_t>(a.shape(), a.shape() + a.ndim()));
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
         const CArray& u, const CArray& gust, const CArray& heading,
         const std::optional<CArray>& decay) {
        prm.validate();
        const py::ssize_t n = heading.size();
        check_size(p, 2 * n, "p");
        check_size(v, 2 * n, "v");
        check_size(u, 2 * n, "u");
        check_size(gust, 2 * n, "gust");
        // the kernel reads the old state and writes the new one into new arrays: no copy
        const DynamicsStart from{p.data(), v.data(), u.data(), gust.data(), heading.data()};
        CArray p2 = like(p), v2 = like(v), u2 = like(u), g2 = like(gust), h2 = like(heading);
        CArray acc = like(p);
        if (v_cmd.size() != 2 * n) throw std::invalid_argument("v_cmd: must have shape (n, 2)");
        if (heading_cmd.size() != n)
          throw std::invalid_argument("heading_cmd: must have shape (n,)");
        if (tau.size() != n) throw std::invalid_argument("tau: must have shape (n,)");
        if (decay && decay->size() != n) throw std::invalid_argument("decay: must have shape (n,)");
        const double* decay_ptr = decay ? decay->data() : nullptr;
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
                        tau.data(), decay_ptr, noise_ptr, from, s);
        }
        return py::make_tuple(p2, v2, u2, g2, h2, acc);
      },
      py::arg("params"), py::arg("dt"), py::arg("v_cmd"), py::arg("heading_cmd"), py::arg("tau"),
      py::arg("gust_noise"), py::arg("p"), py::arg("v"), py::arg("u"), py::arg("gust"),
      py::arg("heading"), py::arg("decay") = py::none(),
      "One period of the kinematic dynamics of n UAVs; returns new (p, v, u, gust, heading, "
      "acc_mean) arrays (see swarmfly.sim.World.step). decay: dynamics_decay(params, dt, tau), "
      "or None to compute it here.");

  m.def(
      "dynamics_decay",
      [](const DynamicsParams& prm, double dt, const CArray& tau) {
        prm.validate();
        if (!(dt > 0.0) || !std::isfinite(dt)) fail("dt", "must be finite and > 0, got " + fmt(dt));
        for (py::ssize_t k = 0; k < tau.size(); ++k)
          if (!(tau.data()[k] > 0.0))
            fail("tau", "must be > 0, agent " + std::to_string(k) + " is not");
        CArray out = like(tau);
        dynamics_decay(prm, static_cast<std::size_t>(tau.size()), dt, tau.data(),
                       out.mutable_data());
        return out;
      },
      py::arg("params"), py::arg("dt"), py::arg("tau"),
      "exp(-h / tau) per UAV, h = dt / substeps: the decay of the velocity response that "
      "step_dynamics takes as its decay argument (the same bits as its own).");
}

}  // namespace swarmfly::py_bindings
