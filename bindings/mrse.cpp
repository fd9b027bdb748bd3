// Enhanced MRSE, velocity-only MRSE and the adaptive VIO fusion. Shapes and dtypes are
// checked by swarmfly/mrse.py; here only sizes are re-checked before raw pointers are used.
#include "swarmfly/mrse.hpp"

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include <string>

#include "bindings.hpp"
#include "swarmfly/fusion.hpp"

namespace swarmfly::py_bindings {

namespace {
using CArray = py::array_t<double, py::array::c_style | py::array::forcecast>;
using I64Array = py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>;
using I8Array = py::array_t<std::int8_t, py::array::c_style | py::array::forcecast>;
using I32Array = py::array_t<std::int32_t, py::array::c_style | py::array::forcecast>;
using BArray = py::array_t<bool, py::array::c_style | py::array::forcecast>;

void need(const char* name, py::ssize_t got, std::size_t want) {
  if (static_cast<std::size_t>(got) != want)
    throw std::invalid_argument(std::string(name) + ": expected " + std::to_string(want) +
                                " entries, got " + std::to_string(got));
}

std::vector<NeighbourObservation> observations(const I64Array& id, const CArray& p,
                                               const CArray& p_cov, const CArray& v,
                                               const CArray& v_cov, const CArray& z,
                                               const CArray& R) {
  const std::size_t k = static_cast<std::size_t>(id.size());
  need("p", p.size(), 2 * k);
  need("p_cov", p_cov.size(), 4 * k);
  need("v", v.size(), 2 * k);
  need("v_cov", v_cov.size(), 4 * k);
  need("z", z.size(), 2 * k);
  need("R", R.size(), 4 * k);
  std::vector<NeighbourObservation> obs(k);
  for (std::size_t i = 0; i < k; ++i) {
    NeighbourObservation& o = obs[i];
    o.id = id.data()[i];
    o.p = Vec2(p.data()[2 * i], p.data()[2 * i + 1]);
    o.v = Vec2(v.data()[2 * i], v.data()[2 * i + 1]);
    o.z = Vec2(z.data()[2 * i], z.data()[2 * i + 1]);
    o.p_cov << p_cov.data()[4 * i], p_cov.data()[4 * i + 1], p_cov.data()[4 * i + 2],
        p_cov.data()[4 * i + 3];
    o.v_cov << v_cov.data()[4 * i], v_cov.data()[4 * i + 1], v_cov.data()[4 * i + 2],
        v_cov.data()[4 * i + 3];
    o.R << R.data()[4 * i], R.data()[4 * i + 1], R.data()[4 * i + 2], R.data()[4 * i + 3];
  }
  return obs;
}

py::tuple result(const MrseUpdate& u) {
  return py::make_tuple(static_cast<int>(u.status), u.nis);
}

template <typename F>
py::dict replay_call(F&& run, CArray t, I8Array kind, I64Array id, CArray z, CArray R, CArray nb_p,
                     CArray nb_p_cov, CArray nb_v, CArray nb_v_cov) {
  const std::size_t n = static_cast<std::size_t>(t.size());
  need("kind", kind.size(), n);
  need("id", id.size(), n);
  need("z", z.size(), 2 * n);
  need("R", R.size(), 4 * n);
  need("nb_p", nb_p.size(), 2 * n);
  need("nb_p_cov", nb_p_cov.size(), 4 * n);
  need("nb_v", nb_v.size(), 2 * n);
  need("nb_v_cov", nb_v_cov.size(), 4 * n);
  MrseEventLog log;
  log.n = n;
  log.t = t.data();
  log.kind = kind.data();
  log.id = id.data();
  log.z = z.data();
  log.R = R.data();
  log.nb_p = nb_p.data();
  log.nb_p_cov = nb_p_cov.data();
  log.nb_v = nb_v.data();
  log.nb_v_cov = nb_v_cov.data();
  MrseReplayResult r;
  {
    py::gil_scoped_release release;
    r = run(log);
  }
  const auto sn = static_cast<py::ssize_t>(n);
  py::array_t<double> state({sn, py::ssize_t{6}});
  std::copy(r.state.begin(), r.state.end(), state.mutable_data());
  py::array_t<double> cov({sn, py::ssize_t{6}, py::ssize_t{6}});
  std::copy(r.covariance.begin(), r.covariance.end(), cov.mutable_data());
  py::array_t<double> nis(sn);
  std::copy(r.nis.begin(), r.nis.end(), nis.mutable_data());
  py::array_t<std::int8_t> status(sn);
  std::copy(r.status.begin(), r.status.end(), status.mutable_data());
  py::dict out;
  out["state"] = state;
  out["covariance"] = cov;
  out["nis"] = nis;
  out["status"] = status;
  return out;
}

py::dict fused_dict(const FusedState& s) {
  py::dict d;
  d["p"] = Vec2(s.p);
  d["v"] = Vec2(s.v);
  d["a"] = Vec2(s.a);
  d["lambda"] = s.lambda;
  d["lambda_e"] = s.lambda_e;
  d["t_A"] = s.t_A;
  return d;
}

}  // namespace

void bind_mrse(py::module_& m) {
  py::class_<EnhancedMrseParams>(m, "EnhancedMrseParams")
      .def(py::init<>())
      .def_readwrite("tau", &EnhancedMrseParams::tau)
      .def_readwrite("velocity_from_acceleration", &EnhancedMrseParams::velocity_from_acceleration)
      .def_readwrite("process_noise", &EnhancedMrseParams::process_noise)
      .def_readwrite("initial_covariance", &EnhancedMrseParams::initial_covariance)
      .def_readwrite("gate_probability", &EnhancedMrseParams::gate_probability)
      .def("validate", &EnhancedMrseParams::validate);

  py::class_<VelocityMrseParams>(m, "VelocityMrseParams")
      .def(py::init<>())
      .def_readwrite("process_noise", &VelocityMrseParams::process_noise)
      .def_readwrite("initial_covariance", &VelocityMrseParams::initial_covariance)
      .def_readwrite("baseline", &VelocityMrseParams::baseline)
      .def_readwrite("max_baseline", &VelocityMrseParams::max_baseline)
      .def_readwrite("gate_probability", &VelocityMrseParams::gate_probability)
      .def("validate", &VelocityMrseParams::validate);

  py::class_<AdaptiveFusionParams>(m, "AdaptiveFusionParams")
      .def(py::init<>())
      .def_readwrite("rate", &AdaptiveFusionParams::rate)
      .def_readwrite("max_features", &AdaptiveFusionParams::max_features)
      .def_readwrite("age_average_time", &AdaptiveFusionParams::age_average_time)
      .def_readwrite("initial_age_average", &AdaptiveFusionParams::initial_age_average)
      .def_readwrite("initial_lambda", &AdaptiveFusionParams::initial_lambda)
      .def("validate", &AdaptiveFusionParams::validate);

  m.def("focal_transition", &focal_transition, py::arg("dt"), py::arg("tau"),
        py::arg("velocity_from_acceleration") = true);
  m.def(
      "focal_input", [](double dt, double tau) { return Eigen::MatrixXd(focal_input(dt, tau)); },
      py::arg("dt"), py::arg("tau"));
  m.def(
      "self_position_from_neighbours",
      [](I64Array id, CArray p, CArray p_cov, CArray v, CArray v_cov, CArray z,
         CArray R) -> py::object {
        const auto m2 = self_position_from_neighbours(observations(id, p, p_cov, v, v_cov, z, R));
        if (!m2) return py::none();
        return py::make_tuple(Vec2(m2->z), Mat2(m2->R), m2->used);
      },
      py::arg("id"), py::arg("p"), py::arg("p_cov"), py::arg("v"), py::arg("v_cov"), py::arg("z"),
      py::arg("R"));

  py::class_<EnhancedMrse>(m, "EnhancedMrse")
      .def(py::init<const EnhancedMrseParams&, double, const Vec6&>(), py::arg("params"),
           py::arg("t0"), py::arg("x0"))
      .def("set_input", &EnhancedMrse::set_input, py::arg("v_d"))
      .def("predict", py::overload_cast<double>(&EnhancedMrse::predict), py::arg("t"))
      .def("predict", py::overload_cast<double, const Vec2&>(&EnhancedMrse::predict), py::arg("t"),
           py::arg("v_d"))
      .def(
          "update_position",
          [](EnhancedMrse& f, double t, const Vec2& z, const Mat2& R) {
            return result(f.update_position(t, z, R));
          },
          py::arg("t"), py::arg("z"), py::arg("R"))
      .def(
          "update_acceleration",
          [](EnhancedMrse& f, double t, const Vec2& a, const Mat2& R) {
            return result(f.update_acceleration(t, a, R));
          },
          py::arg("t"), py::arg("a"), py::arg("R"))
      .def(
          "update_neighbours",
          [](EnhancedMrse& f, double t, I64Array id, CArray p, CArray p_cov, CArray v, CArray v_cov,
             CArray z, CArray R) {
            return result(f.update_neighbours(t, observations(id, p, p_cov, v, v_cov, z, R)));
          },
          py::arg("t"), py::arg("id"), py::arg("p"), py::arg("p_cov"), py::arg("v"),
          py::arg("v_cov"), py::arg("z"), py::arg("R"))
      .def("state", [](const EnhancedMrse& f) { return Vec6(f.state()); })
      .def("covariance", [](const EnhancedMrse& f) { return Mat6(f.covariance()); })
      .def("input", [](const EnhancedMrse& f) { return Vec2(f.input()); })
      .def("stamp", &EnhancedMrse::stamp)
      .def("reset", &EnhancedMrse::reset, py::arg("t0"), py::arg("x0"), py::arg("P0"));

  py::class_<VelocityMrse>(m, "VelocityMrse")
      .def(py::init<const VelocityMrseParams&, double, const Vec6&>(), py::arg("params"),
           py::arg("t0"), py::arg("x0"))
      .def("set_input", &VelocityMrse::set_input, py::arg("v_d"))
      .def("predict", py::overload_cast<double>(&VelocityMrse::predict), py::arg("t"))
      .def("predict", py::overload_cast<double, const Vec2&>(&VelocityMrse::predict), py::arg("t"),
           py::arg("v_d"))
      .def(
          "update_velocity",
          [](VelocityMrse& f, double t, const Vec2& v, const Mat2& R) {
            return result(f.update_velocity(t, v, R));
          },
          py::arg("t"), py::arg("v"), py::arg("R"))
      .def(
          "update_acceleration",
          [](VelocityMrse& f, double t, const Vec2& a, const Mat2& R) {
            return result(f.update_acceleration(t, a, R));
          },
          py::arg("t"), py::arg("a"), py::arg("R"))
      .def(
          "update_neighbours",
          [](VelocityMrse& f, double t, I64Array id, CArray p, CArray p_cov, CArray v, CArray v_cov,
             CArray z, CArray R) {
            return result(f.update_neighbours(t, observations(id, p, p_cov, v, v_cov, z, R)));
          },
          py::arg("t"), py::arg("id"), py::arg("p"), py::arg("p_cov"), py::arg("v"),
          py::arg("v_cov"), py::arg("z"), py::arg("R"))
      .def("state", [](const VelocityMrse& f) { return Vec6(f.state()); })
      .def("covariance", [](const VelocityMrse& f) { return Mat6(f.covariance()); })
      .def("stamp", &VelocityMrse::stamp)
      .def("reset", &VelocityMrse::reset, py::arg("t0"), py::arg("x0"), py::arg("P0"));

  m.def(
      "replay_enhanced",
      [](const EnhancedMrseParams& params, double t0, const Vec6& x0, CArray t, I8Array kind,
         I64Array id, CArray z, CArray R, CArray nb_p, CArray nb_p_cov, CArray nb_v,
         CArray nb_v_cov) {
        return replay_call(
            [&](const MrseEventLog& log) { return replay_enhanced(params, t0, x0, log); }, t, kind,
            id, z, R, nb_p, nb_p_cov, nb_v, nb_v_cov);
      },
      py::arg("params"), py::arg("t0"), py::arg("x0"), py::arg("t"), py::arg("kind"), py::arg("id"),
      py::arg("z"), py::arg("R"), py::arg("nb_p"), py::arg("nb_p_cov"), py::arg("nb_v"),
      py::arg("nb_v_cov"));
  m.def(
      "replay_velocity",
      [](const VelocityMrseParams& params, double t0, const Vec6& x0, CArray t, I8Array kind,
         I64Array id, CArray z, CArray R, CArray nb_p, CArray nb_p_cov, CArray nb_v,
         CArray nb_v_cov) {
        return replay_call(
            [&](const MrseEventLog& log) { return replay_velocity(params, t0, x0, log); }, t, kind,
            id, z, R, nb_p, nb_p_cov, nb_v, nb_v_cov);
      },
      py::arg("params"), py::arg("t0"), py::arg("x0"), py::arg("t"), py::arg("kind"), py::arg("id"),
      py::arg("z"), py::arg("R"), py::arg("nb_p"), py::arg("nb_p_cov"), py::arg("nb_v"),
      py::arg("nb_v_cov"));

  m.def("lambda_estimate", &lambda_estimate, py::arg("c_f"), py::arg("C_f"), py::arg("age_sum"),
        py::arg("t_A"));
  m.def("lambda_step", &lambda_step, py::arg("lambda_prev"), py::arg("lambda_e"), py::arg("q"),
        py::arg("dt"));

  py::class_<AdaptiveFusion>(m, "AdaptiveFusion")
      .def(py::init<const AdaptiveFusionParams&>(), py::arg("params"))
      .def(
          "step",
          [](AdaptiveFusion& f, double dt, const Vec2& p, const Vec2& v, const Vec2& a, int count,
             double age_sum, bool ok, const Vec6& mrse) {
            VioFrame vio{p, v, a, count, age_sum, ok};
            return fused_dict(f.step(dt, vio, mrse));
          },
          py::arg("dt"), py::arg("p"), py::arg("v"), py::arg("a"), py::arg("count"),
          py::arg("age_sum"), py::arg("ok"), py::arg("mrse"))
      .def("last", [](const AdaptiveFusion& f) { return fused_dict(f.last()); })
      .def("started", &AdaptiveFusion::started)
      .def("reset", &AdaptiveFusion::reset);

  m.def(
      "fuse_replay",
      [](const AdaptiveFusionParams& params, CArray dt, CArray vio_p, CArray vio_v, CArray vio_a,
         I32Array count, CArray age_sum, BArray ok, CArray mrse) {
        const std::size_t n = static_cast<std::size_t>(dt.size());
        need("vio_p", vio_p.size(), 2 * n);
        need("vio_v", vio_v.size(), 2 * n);
        need("vio_a", vio_a.size(), 2 * n);
        need("count", count.size(), n);
        need("age_sum", age_sum.size(), n);
        need("ok", ok.size(), n);
        need("mrse", mrse.size(), 6 * n);
        const auto sn = static_cast<py::ssize_t>(n);
        py::array_t<double> p({sn, py::ssize_t{2}}), v({sn, py::ssize_t{2}}),
            a({sn, py::ssize_t{2}}), lam(sn), lam_e(sn), t_A(sn);
        const double *dtp = dt.data(), *pp = vio_p.data(), *vp = vio_v.data(), *ap = vio_a.data(),
                     *sp = age_sum.data(), *mp = mrse.data();
        const std::int32_t* cp = count.data();
        const bool* okp = ok.data();
        double *po = p.mutable_data(), *vo = v.mutable_data(), *ao = a.mutable_data(),
               *lo = lam.mutable_data(), *eo = lam_e.mutable_data(), *to = t_A.mutable_data();
        AdaptiveFusion f(params);
        {
          py::gil_scoped_release release;
          for (std::size_t i = 0; i < n; ++i) {
            VioFrame vio{Vec2(pp[2 * i], pp[2 * i + 1]),
                         Vec2(vp[2 * i], vp[2 * i + 1]),
                         Vec2(ap[2 * i], ap[2 * i + 1]),
                         cp[i],
                         sp[i],
                         okp[i]};
            const FusedState s = f.step(dtp[i], vio, Eigen::Map<const Vec6>(mp + 6 * i));
            Eigen::Map<Vec2>(po + 2 * i) = s.p;
            Eigen::Map<Vec2>(vo + 2 * i) = s.v;
            Eigen::Map<Vec2>(ao + 2 * i) = s.a;
            lo[i] = s.lambda;
            eo[i] = s.lambda_e;
            to[i] = s.t_A;
          }
        }
        py::dict out;
        out["p"] = p;
        out["v"] = v;
        out["a"] = a;
        out["lambda"] = lam;
        out["lambda_e"] = lam_e;
        out["t_A"] = t_A;
        return out;
      },
      py::arg("params"), py::arg("dt"), py::arg("vio_p"), py::arg("vio_v"), py::arg("vio_a"),
      py::arg("count"), py::arg("age_sum"), py::arg("ok"), py::arg("mrse"));
}

}  // namespace swarmfly::py_bindings
