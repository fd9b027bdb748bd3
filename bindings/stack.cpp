// Bindings of the batched onboard stack. Thin: swarmfly/stack.py checks shapes, dtypes and
// names the fields; here every array's size is checked once more (so a direct call can never
// read out of bounds) and the core validates the values. The step runs with the GIL released
// after the inputs are pinned as C-contiguous arrays and the outputs allocated. Its arrays are
// taken as they are (noconvert: C-contiguous, of the exact dtype), never converted: a frame
// field reassigned after construction with a list or another dtype would be cast (0.5 to
// True), so it is a TypeError here, and OnboardStack.step checks the frame again, naming the
// field. The simulation's frames are of the exact dtypes, so they are never converted.
#include "swarmfly/stack.hpp"

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include <string>

#include "bindings.hpp"

namespace swarmfly::py_bindings {

namespace {
// An array argument taken as it is, never converted (see the comment at the top): CArr's
// forcecast flag then never acts, since pybind11 converts only in its second, converting pass.
py::arg exact(const char* name) {
  return py::arg(name).noconvert();
}
}  // namespace

void bind_stack(py::module_& m) {
  py::class_<StackParams>(m, "StackParams")
      .def(py::init<>())
      .def_readwrite("bank", &StackParams::bank)
      .def_readwrite("target", &StackParams::target)
      .def_readwrite("flocking", &StackParams::flocking)
      .def_readwrite("mrse", &StackParams::mrse)
      .def_readwrite("fusion", &StackParams::fusion)
      .def_readwrite("velocity", &StackParams::velocity)
      .def_readwrite("imu_sigma", &StackParams::imu_sigma)
      .def_readwrite("nominal_period", &StackParams::nominal_period)
      .def_readwrite("comm_velocity_sigma", &StackParams::comm_velocity_sigma)
      .def_readwrite("velocity_estimator", &StackParams::velocity_estimator)
      .def_readwrite("fuse_vio", &StackParams::fuse_vio)
      .def("validate", &StackParams::validate);

  py::class_<OnboardStack>(m, "OnboardStack")
      .def(py::init<int, int, const StackParams&, bool, int>(), py::arg("n_worlds"),
           py::arg("n_agents"), py::arg("params"), py::arg("comm"), py::arg("threads") = 1)
      .def(
          "step",
          [](OnboardStack& s, double t, CArr<std::int32_t> obs_world,
             CArr<std::int32_t> obs_observer, CArr<std::int32_t> obs_observed, CArr<double> obs_t,
             CArr<double> obs_z, CArr<double> obs_R, CArr<double> imu_acc, CArr<double> vio_p,
             CArr<double> vio_v, CArr<double> vio_a, CArr<std::int32_t> vio_count,
             CArr<double> vio_age_sum, CArr<bool> vio_ok, CArr<std::int32_t> comm_world,
             CArr<std::int32_t> comm_receiver, CArr<std::int32_t> comm_sender, CArr<double> comm_t,
             CArr<double> comm_v, CArr<double> goal_L, CArr<double> target_z, CArr<double> target_R,
             CArr<bool> target_seen) {
            const std::size_t total =
                static_cast<std::size_t>(s.n_worlds()) * static_cast<std::size_t>(s.n_agents());
            const std::size_t M = static_cast<std::size_t>(obs_world.size());
            const std::size_t K = static_cast<std::size_t>(comm_world.size());
            SensorFrameView f;
            f.t = t;
            f.n_obs = M;
            f.obs_world = data_of(obs_world, "obs_world", M);
            f.obs_observer = data_of(obs_observer, "obs_observer", M);
            f.obs_observed = data_of(obs_observed, "obs_observed", M);
            f.obs_t = data_of(obs_t, "obs_t", M);
            f.obs_z = data_of(obs_z, "obs_z", 2 * M);
            f.obs_R = data_of(obs_R, "obs_R", 4 * M);
            f.imu_acc = data_of(imu_acc, "imu_acc", 2 * total);
            f.vio_p = data_of(vio_p, "vio_p", 2 * total);
            f.vio_v = data_of(vio_v, "vio_v", 2 * total);
            f.vio_a = data_of(vio_a, "vio_a", 2 * total);
            f.vio_count = data_of(vio_count, "vio_count", total);
            f.vio_age_sum = data_of(vio_age_sum, "vio_age_sum", total);
            f.vio_ok = data_of(vio_ok, "vio_ok", total);
            f.n_comm = K;
            f.comm_world = data_of(comm_world, "comm_world", K);
            f.comm_receiver = data_of(comm_receiver, "comm_receiver", K);
            f.comm_sender = data_of(comm_sender, "comm_sender", K);
            f.comm_t = data_of(comm_t, "comm_t", K);
            f.comm_v = data_of(comm_v, "comm_v", 2 * K);
            f.goal_L = data_of(goal_L, "goal_L", 2 * total);
            f.target_z = data_of(target_z, "target_z", 2 * total);
            f.target_R = data_of(target_R, "target_R", 4 * total);
            f.target_seen = data_of(target_seen, "target_seen", total);

            const auto B = static_cast<py::ssize_t>(s.n_worlds());
            const auto N = static_cast<py::ssize_t>(s.n_agents());
            py::array_t<double> v_cmd({B, N, py::ssize_t{2}});
            py::array_t<double> heading({B, N});
            py::array_t<double> p_est({B, N, py::ssize_t{2}});
            py::array_t<double> v_est({B, N, py::ssize_t{2}});
            py::array_t<double> lam({B, N});
            py::array_t<std::int32_t> n_nb({B, N});
            StackOutputView out{v_cmd.mutable_data(), heading.mutable_data(), p_est.mutable_data(),
                                v_est.mutable_data(), lam.mutable_data(),     n_nb.mutable_data()};
            {
              py::gil_scoped_release release;
              s.step(f, out);
            }
            py::dict d;
            d["v_cmd"] = v_cmd;
            d["heading_cmd"] = heading;
            d["p_est"] = p_est;
            d["v_est"] = v_est;
            d["lam"] = lam;
            d["n_neighbours"] = n_nb;
            return d;
          },
          py::arg("t"), exact("obs_world"), exact("obs_observer"), exact("obs_observed"),
          exact("obs_t"), exact("obs_z"), exact("obs_R"), exact("imu_acc"), exact("vio_p"),
          exact("vio_v"), exact("vio_a"), exact("vio_count"), exact("vio_age_sum"), exact("vio_ok"),
          exact("comm_world"), exact("comm_receiver"), exact("comm_sender"), exact("comm_t"),
          exact("comm_v"), exact("goal_L"), exact("target_z"), exact("target_R"),
          exact("target_seen"))
      .def_property_readonly("n_worlds", &OnboardStack::n_worlds)
      .def_property_readonly("n_agents", &OnboardStack::n_agents)
      .def_property("threads", &OnboardStack::threads, &OnboardStack::set_threads)
      .def_property_readonly("comm", &OnboardStack::comm)
      .def_property_readonly("time", &OnboardStack::time)
      .def("total_tracks", &OnboardStack::total_tracks)
      .def("memory_bytes", &OnboardStack::memory_bytes)
      .def(
          "track_ids",
          [](const OnboardStack& s, int world, int agent) { return s.bank(world, agent).ids(); },
          py::arg("world"), py::arg("agent"))
      .def(
          "track_state",
          [](const OnboardStack& s, int world, int agent, std::int64_t id) {
            return Vec6(s.bank(world, agent).track(id).x);
          },
          py::arg("world"), py::arg("agent"), py::arg("uav_id"))
      .def(
          "track_covariance",
          [](const OnboardStack& s, int world, int agent, std::int64_t id) {
            return Mat6(s.bank(world, agent).track(id).P);
          },
          py::arg("world"), py::arg("agent"), py::arg("uav_id"))
      .def(
          "bank_stats",
          [](const OnboardStack& s, int world, int agent) {
            return stats_dict(s.bank(world, agent).stats());
          },
          py::arg("world"), py::arg("agent"))
      .def("mrse_state", &OnboardStack::mrse_state, py::arg("world"), py::arg("agent"))
      .def("reset", &OnboardStack::reset);
}

}  // namespace swarmfly::py_bindings
