// Bindings of the sensor simulation (cpp/include/swarmfly/sensors.hpp). Thin: swarmfly/sim
// builds the parameter structs from its dataclasses (to_core) and passes the world's arrays;
// here every array's size is checked (so a direct call can never read out of bounds), the
// outputs are allocated as NumPy arrays, and the simulation runs with the GIL released.
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include <cstring>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "bindings.hpp"
#include "swarmfly/sensors.hpp"

namespace swarmfly::py_bindings {

namespace {
template <typename T>
py::array_t<T> copy_out(const std::vector<T>& v, std::vector<py::ssize_t> shape) {
  py::array_t<T> a(shape);
  // the first a.size() entries (a row buffer may be longer than this period's rows)
  const auto n = static_cast<std::size_t>(a.size());
  if (n > v.size()) throw std::logic_error("copy_out: buffer shorter than its rows");
  if (n > 0) std::memcpy(a.mutable_data(), v.data(), n * sizeof(T));
  return a;
}

/// The first `rows` entries of `shape`'s size of a row buffer as a NumPy array that owns the
/// buffer (moved into a capsule, freed with the array): the frame's row arrays without a copy.
template <typename T>
py::array_t<T> hand_over(RowVector<T>&& v, std::vector<py::ssize_t> shape) {
  py::ssize_t n = 1;
  for (const py::ssize_t d : shape) n *= d;
  if (static_cast<std::size_t>(n) > v.size())
    throw std::logic_error("hand_over: buffer shorter than its rows");
  if (n == 0) return py::array_t<T>(shape);  // no rows: nothing to hand over
  auto* owner = new RowVector<T>(std::move(v));
  const py::capsule base(owner, [](void* b) { delete static_cast<RowVector<T>*>(b); });
  return py::array_t<T>(shape, owner->data(), base);
}

/// The frame's field names, created once (and never freed: no Python call at exit).
enum Field {
  kObsWorld,
  kObsObserver,
  kObsObserved,
  kObsT,
  kObsZ,
  kObsR,
  kImuAcc,
  kVioP,
  kVioV,
  kVioA,
  kVioCount,
  kVioAgeSum,
  kVioOk,
  kCommWorld,
  kCommReceiver,
  kCommSender,
  kCommT,
  kCommV,
  kTargetZ,
  kTargetR,
  kTargetSeen,
  kFields
};
const py::str& key(Field f) {
  static const auto* keys = [] {
    const char* names[kFields] = {
        "obs_world", "obs_observer", "obs_observed",  "obs_t",       "obs_z",     "obs_R",
        "imu_acc",   "vio_p",        "vio_v",         "vio_a",       "vio_count", "vio_age_sum",
        "vio_ok",    "comm_world",   "comm_receiver", "comm_sender", "comm_t",    "comm_v",
        "target_z",  "target_R",     "target_seen"};
    auto* k = new std::vector<py::str>();
    for (const char* n : names) k->emplace_back(n);
    return k;
  }();
  return (*keys)[static_cast<std::size_t>(f)];
}

SensorSeeds seeds_of(const std::vector<std::uint64_t>& s) {
  if (s.size() != 6)
    throw std::invalid_argument("seeds: expected 6 (uvdar, phase, imu, vio, comm, target), got " +
                                std::to_string(s.size()));
  SensorSeeds out;
  out.uvdar = s[0];
  out.phase = s[1];
  out.imu = s[2];
  out.vio = s[3];
  out.comm = s[4];
  out.target = s[5];
  return out;
}
}  // namespace

void bind_sim(py::module_& m) {
  py::class_<UvdarParams>(m, "UvdarParams")
      .def(py::init<>())
      .def_readwrite("rate_hz", &UvdarParams::rate_hz)
      .def_readwrite("fov_deg", &UvdarParams::fov_deg)
      .def_readwrite("max_range", &UvdarParams::max_range)
      .def_readwrite("min_range", &UvdarParams::min_range)
      .def_readwrite("p_three_markers", &UvdarParams::p_three_markers)
      .def_readwrite("p_marker_miss", &UvdarParams::p_marker_miss)
      .def_readwrite("p_dropout", &UvdarParams::p_dropout)
      .def_readwrite("p_false", &UvdarParams::p_false)
      .def_readwrite("radial_rel_3", &UvdarParams::radial_rel_3)
      .def_readwrite("lateral_rel_3", &UvdarParams::lateral_rel_3)
      .def_readwrite("radial_rel_2", &UvdarParams::radial_rel_2)
      .def_readwrite("lateral_abs_2", &UvdarParams::lateral_abs_2)
      .def_readwrite("distance_guess_1", &UvdarParams::distance_guess_1)
      .def_readwrite("radial_sigma_1", &UvdarParams::radial_sigma_1)
      .def_readwrite("radial_bias_rel", &UvdarParams::radial_bias_rel)
      .def_readwrite("non_gaussian", &UvdarParams::non_gaussian)
      .def_readwrite("t_dof", &UvdarParams::t_dof)
      .def_readwrite("claim_scale", &UvdarParams::claim_scale)
      .def("validate", &UvdarParams::validate);

  py::class_<ImuParams>(m, "ImuParams")
      .def(py::init<>())
      .def_readwrite("noise_density", &ImuParams::noise_density)
      .def_readwrite("bias_random_walk", &ImuParams::bias_random_walk)
      .def_readwrite("bias_initial_sigma", &ImuParams::bias_initial_sigma)
      .def_readwrite("rate_hz", &ImuParams::rate_hz)
      .def("validate", &ImuParams::validate);

  py::class_<VioParams>(m, "VioParams")
      .def(py::init<>())
      .def_readwrite("capacity", &VioParams::capacity)
      .def_readwrite("blur_speed", &VioParams::blur_speed)
      .def_readwrite("texture_loss_rate", &VioParams::texture_loss_rate)
      .def_readwrite("sudden_loss_rate", &VioParams::sudden_loss_rate)
      .def_readwrite("max_features", &VioParams::max_features)
      .def_readwrite("min_features", &VioParams::min_features)
      .def_readwrite("birth_fraction", &VioParams::birth_fraction)
      .def_readwrite("footprint", &VioParams::footprint)
      .def_readwrite("sudden_loss_fraction", &VioParams::sudden_loss_fraction)
      .def_readwrite("reinit_time", &VioParams::reinit_time)
      .def_readwrite("vel_noise", &VioParams::vel_noise)
      .def_readwrite("acc_noise", &VioParams::acc_noise)
      .def_readwrite("bias_rw", &VioParams::bias_rw)
      .def_readwrite("bias_tau", &VioParams::bias_tau)
      .def_readwrite("quality_floor", &VioParams::quality_floor)
      .def("validate", &VioParams::validate);

  py::class_<CommParams>(m, "CommParams")
      .def(py::init<>())
      .def_readwrite("enabled", &CommParams::enabled)
      .def_readwrite("rate_hz", &CommParams::rate_hz)
      .def_readwrite("p_loss", &CommParams::p_loss)
      .def_readwrite("latency", &CommParams::latency)
      .def_readwrite("max_range", &CommParams::max_range)
      .def("validate", &CommParams::validate);

  py::class_<TargetSensorParams>(m, "TargetSensorParams")
      .def(py::init<>())
      .def_readwrite("sigma0", &TargetSensorParams::sigma0)
      .def_readwrite("sigma_rel", &TargetSensorParams::sigma_rel)
      .def_readwrite("max_range", &TargetSensorParams::max_range)
      .def_readwrite("p_miss", &TargetSensorParams::p_miss)
      .def("validate", &TargetSensorParams::validate);

  py::class_<SensorParams>(m, "SensorParams")
      .def(py::init<>())
      .def_readwrite("uvdar", &SensorParams::uvdar)
      .def_readwrite("imu", &SensorParams::imu)
      .def_readwrite("vio", &SensorParams::vio)
      .def_readwrite("comm", &SensorParams::comm)
      .def_readwrite("target", &SensorParams::target)
      .def_readwrite("v_max", &SensorParams::v_max)
      .def("validate", &SensorParams::validate);

  m.def(
      "uvdar_measure",
      [](const UvdarParams& params, std::uint64_t seed, CArr<double> rel, CArr<double> heading) {
        params.validate();
        const auto n = static_cast<std::size_t>(heading.size());
        const double* r = data_of(rel, "rel", 2 * n);
        const double* h = heading.data();
        const auto sn = static_cast<py::ssize_t>(n);
        py::array_t<bool> vis(sn);
        py::array_t<double> z({sn, py::ssize_t{2}});
        py::array_t<double> R({sn, py::ssize_t{2}, py::ssize_t{2}});
        bool* pv = vis.mutable_data();
        double* pz = z.mutable_data();
        double* pR = R.mutable_data();
        {
          py::gil_scoped_release release;
          Rng rng(seed);
          for (std::size_t k = 0; k < n; ++k) {
            const UvdarSample s = uvdar_measure(params, rng, r[2 * k], r[2 * k + 1], h[k]);
            pv[k] = s.visible;
            std::memcpy(pz + 2 * k, s.z, sizeof(s.z));
            std::memcpy(pR + 4 * k, s.R, sizeof(s.R));
          }
        }
        return py::make_tuple(vis, z, R);
      },
      py::arg("params"), py::arg("seed"), py::arg("rel"), py::arg("heading"));

  py::class_<SensorSuite>(m, "SensorSuite")
      .def(py::init([](int b, int n, const SensorParams& p, const std::vector<std::uint64_t>& s) {
             return SensorSuite(b, n, p, seeds_of(s));
           }),
           py::arg("n_worlds"), py::arg("n_agents"), py::arg("params"), py::arg("seeds"))
      .def_property_readonly("n_worlds", &SensorSuite::n_worlds)
      .def_property_readonly("n_agents", &SensorSuite::n_agents)
      .def_property_readonly("params", &SensorSuite::params)
      .def_property_readonly("uvdar_phase",
                             [](const SensorSuite& s) {
                               return copy_out(s.uvdar_phase(), {s.n_worlds(), s.n_agents()});
                             })
      .def_property_readonly("comm_phase",
                             [](const SensorSuite& s) {
                               return copy_out(s.comm_phase(), {s.n_worlds(), s.n_agents()});
                             })
      .def_property_readonly("imu_bias",
                             [](const SensorSuite& s) {
                               return copy_out(s.imu_bias(), {s.n_worlds(), s.n_agents(), 2});
                             })
      .def_property_readonly("vio_bias",
                             [](const SensorSuite& s) {
                               return copy_out(s.vio_bias(), {s.n_worlds(), s.n_agents(), 2});
                             })
      .def(
          "sense",
          [](SensorSuite& s, double t_prev, double t, CArr<double> p, CArr<double> p_prev,
             CArr<double> v, CArr<double> heading, CArr<double> heading_prev, CArr<double> acc_mean,
             CArr<double> v_send, std::optional<CArr<double>> target_p) {
            const py::ssize_t B = s.n_worlds(), N = s.n_agents();
            const auto bn = static_cast<std::size_t>(B * N);
            WorldView view;
            view.t_prev = t_prev;
            view.t = t;
            view.p = data_of(p, "p", 2 * bn);
            view.p_prev = data_of(p_prev, "p_prev", 2 * bn);
            view.v = data_of(v, "v", 2 * bn);
            view.heading = data_of(heading, "heading", bn);
            view.heading_prev = data_of(heading_prev, "heading_prev", bn);
            view.acc_mean = data_of(acc_mean, "acc_mean", 2 * bn);
            view.v_send = data_of(v_send, "v_send", 2 * bn);
            if (target_p)
              view.target_p = data_of(*target_p, "target_p", 2 * static_cast<std::size_t>(B));
            py::array_t<double> imu_acc({B, N, py::ssize_t{2}});
            py::array_t<double> vio_p({B, N, py::ssize_t{2}});
            py::array_t<double> vio_v({B, N, py::ssize_t{2}});
            py::array_t<double> vio_a({B, N, py::ssize_t{2}});
            py::array_t<std::int32_t> vio_count({B, N});
            py::array_t<double> vio_age_sum({B, N});
            py::array_t<bool> vio_ok({B, N});
            py::array_t<double> target_z({B, N, py::ssize_t{2}});
            py::array_t<double> target_R({B, N, py::ssize_t{2}, py::ssize_t{2}});
            py::array_t<bool> target_seen({B, N});
            AgentOutputs out{imu_acc.mutable_data(),   vio_p.mutable_data(),
                             vio_v.mutable_data(),     vio_a.mutable_data(),
                             vio_count.mutable_data(), vio_age_sum.mutable_data(),
                             vio_ok.mutable_data(),    target_z.mutable_data(),
                             target_R.mutable_data(),  target_seen.mutable_data()};
            {
              py::gil_scoped_release release;
              s.sense(view, out);
            }
            // the rows' buffers become the frame's arrays (the suite allocates new ones at
            // the next call), so a frame never aliases the suite's memory and no row is copied
            UvdarRows u;
            CommRows c;
            s.release_rows(u, c);
            const auto M = static_cast<py::ssize_t>(u.size());
            const auto K = static_cast<py::ssize_t>(c.size());
            py::dict d;
            d[key(kObsWorld)] = hand_over(std::move(u.world), {M});
            d[key(kObsObserver)] = hand_over(std::move(u.observer), {M});
            d[key(kObsObserved)] = hand_over(std::move(u.observed), {M});
            d[key(kObsT)] = hand_over(std::move(u.t), {M});
            d[key(kObsZ)] = hand_over(std::move(u.z), {M, 2});
            d[key(kObsR)] = hand_over(std::move(u.R), {M, 2, 2});
            d[key(kImuAcc)] = imu_acc;
            d[key(kVioP)] = vio_p;
            d[key(kVioV)] = vio_v;
            d[key(kVioA)] = vio_a;
            d[key(kVioCount)] = vio_count;
            d[key(kVioAgeSum)] = vio_age_sum;
            d[key(kVioOk)] = vio_ok;
            d[key(kCommWorld)] = hand_over(std::move(c.world), {K});
            d[key(kCommReceiver)] = hand_over(std::move(c.receiver), {K});
            d[key(kCommSender)] = hand_over(std::move(c.sender), {K});
            d[key(kCommT)] = hand_over(std::move(c.t), {K});
            d[key(kCommV)] = hand_over(std::move(c.v), {K, 2});
            d[key(kTargetZ)] = target_z;
            d[key(kTargetR)] = target_R;
            d[key(kTargetSeen)] = target_seen;
            return d;
          },
          py::arg("t_prev"), py::arg("t"), py::arg("p"), py::arg("p_prev"), py::arg("v"),
          py::arg("heading"), py::arg("heading_prev"), py::arg("acc_mean"), py::arg("v_send"),
          py::arg("target_p") = py::none());
}

}  // namespace swarmfly::py_bindings
