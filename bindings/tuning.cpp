#include "swarmfly/tuning.hpp"

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include <optional>

#include "bindings.hpp"
#include "swarmfly/check.hpp"

namespace swarmfly::py_bindings {

namespace {
using CArray = py::array_t<double, py::array::c_style | py::array::forcecast>;
using I8Array = py::array_t<std::int8_t, py::array::c_style | py::array::forcecast>;
using I64Array = py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>;
using RMat32 = Eigen::Matrix<double, 3, 2, Eigen::RowMajor>;

std::vector<double> to_vec(const std::optional<CArray>& a) {
  if (!a) return {};
  return std::vector<double>(a->data(), a->data() + a->size());
}

// Copies the arrays into an owned TuningData (so the solve runs without the GIL).
TuningData make_data(const I64Array& offsets, const CArray& t, const I8Array& kind, const CArray& z,
                     const CArray& R, const std::optional<CArray>& u,
                     const std::optional<CArray>& truth, const std::optional<CArray>& x0) {
  TuningData d;
  for (py::ssize_t i = 0; i < offsets.size(); ++i) {
    const std::int64_t o = offsets.data()[i];
    if (o < 0) fail("run_offsets", "must be >= 0");
    d.run_offsets.push_back(static_cast<std::size_t>(o));
  }
  d.t.assign(t.data(), t.data() + t.size());
  d.kind.assign(kind.data(), kind.data() + kind.size());
  d.z.assign(z.data(), z.data() + z.size());
  d.R.assign(R.data(), R.data() + R.size());
  d.u = to_vec(u);
  d.truth = to_vec(truth);
  d.x0 = to_vec(x0);
  return d;
}

NoiseParams make_params(const Vec6& q, const RMat32& r, const Vec6& init_cov) {
  NoiseParams p;
  p.process_noise = q;
  p.measurement_noise = r;
  p.initial_covariance = init_cov;
  return p;
}

py::array_t<double> arr(const std::vector<double>& v) {
  py::array_t<double> a(static_cast<py::ssize_t>(v.size()));
  std::copy(v.begin(), v.end(), a.mutable_data());
  return a;
}

py::array_t<std::int64_t> arr(const std::vector<int>& v) {
  py::array_t<std::int64_t> a(static_cast<py::ssize_t>(v.size()));
  std::copy(v.begin(), v.end(), a.mutable_data());
  return a;
}

py::dict stats_dict(const ConsistencyStats& s) {
  py::dict d;
  d["nees"] = arr(s.nees);
  d["nees_count"] = arr(s.nees_count);
  d["nees_lo"] = arr(s.nees_lo);
  d["nees_hi"] = arr(s.nees_hi);
  d["nis"] = arr(s.nis);
  d["nis_count"] = arr(s.nis_count);
  d["nis_lo"] = arr(s.nis_lo);
  d["nis_hi"] = arr(s.nis_hi);
  d["nees_fraction_inside"] = s.nees_fraction_inside;
  d["nis_fraction_inside"] = s.nis_fraction_inside;
  d["nees_mean"] = s.nees_mean;
  d["nis_mean"] = s.nis_mean;
  d["gated"] = s.gated;
  d["recreated"] = s.recreated;
  return d;
}

py::dict params_dict(const NoiseParams& p) {
  py::dict d;
  d["process_noise"] = Vec6(p.process_noise);
  d["measurement_noise"] = RMat32(p.measurement_noise);
  d["initial_covariance"] = Vec6(p.initial_covariance);
  return d;
}

TuningMode parse_mode(const std::string& s) {
  if (s == "nees") return TuningMode::Nees;
  if (s == "nis") return TuningMode::Nis;
  fail("mode", "must be 'nees' or 'nis', got '" + s + "'");
}

RModel parse_r_model(const std::string& s) {
  if (s == "diagonal") return RModel::Diagonal;
  if (s == "scaled") return RModel::Scaled;
  fail("r_model", "must be 'diagonal' or 'scaled', got '" + s + "'");
}
}  // namespace

void bind_tuning(py::module_& m) {
  py::class_<TuningOptions>(m, "TuningOptions")
      .def(py::init<>())
      .def_property(
          "mode",
          [](const TuningOptions& o) {
            return std::string(o.mode == TuningMode::Nees ? "nees" : "nis");
          },
          [](TuningOptions& o, const std::string& s) { o.mode = parse_mode(s); })
      .def_property(
          "r_model",
          [](const TuningOptions& o) {
            return std::string(o.r_model == RModel::Diagonal ? "diagonal" : "scaled");
          },
          [](TuningOptions& o, const std::string& s) { o.r_model = parse_r_model(s); })
      .def_readwrite("statistic", &TuningOptions::statistic)
      .def_readwrite("burn_in", &TuningOptions::burn_in)
      .def_readwrite("nis_window", &TuningOptions::nis_window)
      .def_readwrite("whiteness_lags", &TuningOptions::whiteness_lags)
      .def_readwrite("nees_weight", &TuningOptions::nees_weight)
      .def_readwrite("nis_weight", &TuningOptions::nis_weight)
      .def_readwrite("whiteness_weight", &TuningOptions::whiteness_weight)
      .def_readwrite("loss", &TuningOptions::loss)
      .def_readwrite("loss_scale", &TuningOptions::loss_scale)
      .def_property(
          "tune_q",
          [](const TuningOptions& o) { return std::vector<bool>(o.tune_q, o.tune_q + 6); },
          [](TuningOptions& o, const std::vector<bool>& v) {
            if (v.size() != 6) fail("tune_q", "must have 6 entries");
            for (int i = 0; i < 6; ++i) o.tune_q[i] = v[i];
          })
      .def_property(
          "tune_r",
          [](const TuningOptions& o) {
            std::vector<bool> v;
            for (int k = 0; k < 3; ++k)
              for (int a = 0; a < 2; ++a) v.push_back(o.tune_r[k][a]);
            return v;
          },
          [](TuningOptions& o, const std::vector<bool>& v) {
            if (v.size() != 6) fail("tune_r", "must have 6 entries (3 kinds x 2 axes)");
            for (int k = 0; k < 3; ++k)
              for (int a = 0; a < 2; ++a) o.tune_r[k][a] = v[2 * k + a];
          })
      .def_readwrite("log_lower", &TuningOptions::log_lower)
      .def_readwrite("log_upper", &TuningOptions::log_upper)
      .def_readwrite("max_iterations", &TuningOptions::max_iterations)
      .def_readwrite("function_tolerance", &TuningOptions::function_tolerance)
      .def_readwrite("gradient_tolerance", &TuningOptions::gradient_tolerance)
      .def_readwrite("parameter_tolerance", &TuningOptions::parameter_tolerance)
      .def_readwrite("num_threads", &TuningOptions::num_threads)
      .def_readwrite("probability", &TuningOptions::probability)
      .def_readwrite("gate_probability", &TuningOptions::gate_probability)
      .def_readwrite("timeout", &TuningOptions::timeout)
      .def("validate", &TuningOptions::validate);

  m.def(
      "tune_filter",
      [](const std::string& model, double tau, const I64Array& offsets, const CArray& t,
         const I8Array& kind, const CArray& z, const CArray& R, const std::optional<CArray>& u,
         const std::optional<CArray>& truth, const std::optional<CArray>& x0, const Vec6& q,
         const RMat32& r, const Vec6& init_cov, const TuningOptions& options,
         bool velocity_from_acceleration) {
        if (model != "neighbour" && model != "focal")
          fail("model", "must be 'neighbour' or 'focal', got '" + model + "'");
        const TuningData d = make_data(offsets, t, kind, z, R, u, truth, x0);
        const NoiseParams p = make_params(q, r, init_cov);
        TuningResult res;
        {
          py::gil_scoped_release release;
          res = model == "focal" ? tune_focal(d, p, tau, options, velocity_from_acceleration)
                                 : tune_neighbour(d, p, options);
        }
        py::dict out;
        out["initial"] = params_dict(res.initial);
        out["tuned"] = params_dict(res.tuned);
        out["before"] = stats_dict(res.before);
        out["after"] = stats_dict(res.after);
        py::dict c;
        c["converged"] = res.converged;
        c["usable"] = res.usable;
        c["termination"] = res.termination;
        c["message"] = res.message;
        c["initial_cost"] = res.initial_cost;
        c["final_cost"] = res.final_cost;
        c["iterations"] = res.iterations;
        c["successful_steps"] = res.successful_steps;
        c["unsuccessful_steps"] = res.unsuccessful_steps;
        c["num_residuals"] = res.num_residuals;
        c["num_parameters"] = res.num_parameters;
        c["num_threads_used"] = res.num_threads_used;
        c["time_s"] = res.time_s;
        c["brief_report"] = res.brief_report;
        out["summary"] = c;
        return out;
      },
      py::arg("model"), py::arg("tau"), py::arg("run_offsets"), py::arg("t"), py::arg("kind"),
      py::arg("z"), py::arg("R"), py::arg("u"), py::arg("truth"), py::arg("x0"), py::arg("q"),
      py::arg("r"), py::arg("initial_covariance"), py::arg("options"),
      py::arg("velocity_from_acceleration") = true);

  m.def(
      "evaluate_filter",
      [](const std::string& model, double tau, const I64Array& offsets, const CArray& t,
         const I8Array& kind, const CArray& z, const CArray& R, const std::optional<CArray>& u,
         const std::optional<CArray>& truth, const std::optional<CArray>& x0, const Vec6& q,
         const RMat32& r, const Vec6& init_cov, const std::string& r_model, int burn_in,
         double probability, double gate_probability, double timeout,
         bool velocity_from_acceleration) {
        if (model != "neighbour" && model != "focal")
          fail("model", "must be 'neighbour' or 'focal', got '" + model + "'");
        const TuningData d = make_data(offsets, t, kind, z, R, u, truth, x0);
        const NoiseParams p = make_params(q, r, init_cov);
        const RModel rm = parse_r_model(r_model);
        ConsistencyStats s;
        {
          py::gil_scoped_release release;
          s = model == "focal"
                  ? evaluate_focal(d, p, tau, rm, burn_in, probability, gate_probability, timeout,
                                   velocity_from_acceleration)
                  : evaluate_neighbour(d, p, rm, burn_in, probability, gate_probability, timeout);
        }
        return stats_dict(s);
      },
      py::arg("model"), py::arg("tau"), py::arg("run_offsets"), py::arg("t"), py::arg("kind"),
      py::arg("z"), py::arg("R"), py::arg("u"), py::arg("truth"), py::arg("x0"), py::arg("q"),
      py::arg("r"), py::arg("initial_covariance"), py::arg("r_model"), py::arg("burn_in"),
      py::arg("probability"), py::arg("gate_probability"), py::arg("timeout"),
      py::arg("velocity_from_acceleration") = true);

  m.def("chi2_quantile", &chi2_quantile, py::arg("p"), py::arg("dof"),
        "Quantile of the chi-square distribution with dof degrees of freedom.");
}

}  // namespace swarmfly::py_bindings
