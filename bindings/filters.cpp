#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include "bindings.hpp"
#include "swarmfly/neighbour_bank.hpp"

namespace swarmfly::py_bindings {

namespace {
using CArray = py::array_t<double, py::array::c_style | py::array::forcecast>;

}  // namespace

void bind_filters(py::module_& m) {
  py::class_<NeighbourFilterParams>(m, "NeighbourFilterParams")
      .def(py::init<>())
      .def_readwrite("process_noise", &NeighbourFilterParams::process_noise)
      .def_readwrite("initial_covariance", &NeighbourFilterParams::initial_covariance)
      .def_readwrite("timeout", &NeighbourFilterParams::timeout)
      .def_readwrite("max_velocity_lag", &NeighbourFilterParams::max_velocity_lag)
      .def_readwrite("gate_probability", &NeighbourFilterParams::gate_probability)
      .def("validate", &NeighbourFilterParams::validate);

  py::class_<NeighbourBank>(m, "NeighbourBank")
      .def(py::init<const NeighbourFilterParams&>(), py::arg("params"))
      .def("predict", &NeighbourBank::predict, py::arg("t"))
      .def(
          "update",
          [](NeighbourBank& b, std::int64_t id, double t, int kind, const Vec2& z, const Mat2& R) {
            const UpdateResult r =
                b.update(id, t, kind == 0 ? Observed::Position : Observed::Velocity, z, R);
            return py::make_tuple(static_cast<int>(r.status), r.nis);
          },
          py::arg("uav_id"), py::arg("t"), py::arg("kind"), py::arg("z"), py::arg("R"))
      .def("ids", &NeighbourBank::ids)
      .def("contains", &NeighbourBank::contains, py::arg("uav_id"))
      .def(
          "state", [](const NeighbourBank& b, std::int64_t id) { return Vec6(b.track(id).x); },
          py::arg("uav_id"))
      .def(
          "covariance", [](const NeighbourBank& b, std::int64_t id) { return Mat6(b.track(id).P); },
          py::arg("uav_id"))
      .def(
          "stamp", [](const NeighbourBank& b, std::int64_t id) { return b.track(id).t; },
          py::arg("uav_id"))
      .def("stats", [](const NeighbourBank& b) { return stats_dict(b.stats()); })
      .def("size", &NeighbourBank::size)
      .def("reset", &NeighbourBank::reset);

  m.def(
      "replay",
      [](const NeighbourFilterParams& params, CArray t, py::array_t<std::int64_t> uav_id,
         py::array_t<std::int8_t> kind, CArray z, CArray R, bool store_covariance) {
        const std::size_t n = static_cast<std::size_t>(t.size());
        if (static_cast<std::size_t>(uav_id.size()) != n ||
            static_cast<std::size_t>(kind.size()) != n ||
            static_cast<std::size_t>(z.size()) != 2 * n ||
            static_cast<std::size_t>(R.size()) != 4 * n)
          throw std::invalid_argument(
              "log: t, uav_id, kind, z and R must have n, n, n, 2n, 4n entries");
        const auto sn = static_cast<py::ssize_t>(n);
        py::array_t<double> state({sn, py::ssize_t{6}});
        py::array_t<double> cov =
            store_covariance
                ? py::array_t<double>({sn, py::ssize_t{6}, py::ssize_t{6}})
                : py::array_t<double>({py::ssize_t{0}, py::ssize_t{6}, py::ssize_t{6}});
        py::array_t<double> nis(sn);
        py::array_t<std::int8_t> status(sn);
        ReplayOutput out{state.mutable_data(), store_covariance ? cov.mutable_data() : nullptr,
                         nis.mutable_data(), status.mutable_data()};
        const double* tp = t.data();
        const std::int64_t* ip = uav_id.data();
        const std::int8_t* kp = kind.data();
        const double* zp = z.data();
        const double* rp = R.data();
        BankStats stats;
        {
          py::gil_scoped_release release;
          stats = replay(params, n, tp, ip, kp, zp, rp, out);
        }
        py::dict d;
        d["state"] = state;
        d["covariance"] = cov;
        d["nis"] = nis;
        d["status"] = status;
        d["stats"] = stats_dict(stats);
        return d;
      },
      py::arg("params"), py::arg("t"), py::arg("uav_id"), py::arg("kind"), py::arg("z"),
      py::arg("R"), py::arg("store_covariance") = true);
}

}  // namespace swarmfly::py_bindings
