#include "swarmfly/velocity.hpp"

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include <optional>
#include <string>
#include <vector>

#include "bindings.hpp"
#include "swarmfly/first_order_fit.hpp"

namespace swarmfly::py_bindings {

namespace {
using CArray = py::array_t<double, py::array::c_style | py::array::forcecast>;
using IArray = py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>;
using BArray = py::array_t<std::uint8_t, py::array::c_style | py::array::forcecast>;

void need(bool ok, const std::string& field, const std::string& what) {
  if (!ok) throw std::invalid_argument(field + ": " + what);
}

std::vector<NeighbourEstimate> single_obs(const IArray& ids, const CArray& p, const CArray& v,
                                          const CArray& cov) {
  const std::size_t m = static_cast<std::size_t>(ids.size());
  need(static_cast<std::size_t>(p.size()) == 2 * m, "obs_p", "must have shape (m, 2)");
  need(static_cast<std::size_t>(v.size()) == 2 * m, "obs_v", "must have shape (m, 2)");
  need(static_cast<std::size_t>(cov.size()) == 4 * m, "obs_cov", "must have shape (m, 2, 2)");
  std::vector<NeighbourEstimate> obs(m);
  for (std::size_t r = 0; r < m; ++r) {
    obs[r].id = ids.data()[r];
    obs[r].p = Vec2(p.data()[2 * r], p.data()[2 * r + 1]);
    obs[r].v = Vec2(v.data()[2 * r], v.data()[2 * r + 1]);
    const double* c = cov.data() + 4 * r;
    obs[r].p_cov << c[0], c[1], c[2], c[3];
  }
  return obs;
}

py::dict fit_dict(const FirstOrderFit& f) {
  py::dict d;
  d["q1"] = f.q1;
  d["q2"] = f.q2;
  d["q1_closed_form"] = f.q1_closed_form;
  d["q2_closed_form"] = f.q2_closed_form;
  d["q1_std"] = f.q1_std;
  d["q2_std"] = f.q2_std;
  d["q_correlation"] = f.q_correlation;
  d["n_equations"] = f.n_equations;
  d["n_series"] = f.n_series;
  d["residual_rms"] = f.residual_rms;
  d["residual_sigma"] = f.residual_sigma;
  d["residual_mean"] = f.residual_mean;
  d["residual_max_abs"] = f.residual_max_abs;
  d["residual_rms_x"] = f.residual_rms_x;
  d["residual_rms_y"] = f.residual_rms_y;
  d["r_squared"] = f.r_squared;
  d["reciprocal_condition"] = f.reciprocal_condition;
  d["dc_gain"] = f.dc_gain;
  d["ceres_iterations"] = f.ceres_iterations;
  d["ceres_termination"] = f.ceres_termination;
  py::array_t<double> res(static_cast<py::ssize_t>(f.residuals.size()));
  std::copy(f.residuals.begin(), f.residuals.end(), res.mutable_data());
  d["residuals"] = res;
  return d;
}

}  // namespace

void bind_velocity(py::module_& m) {
  py::enum_<FocalRule>(m, "FocalRule")
      .value("Paper", FocalRule::Paper)
      .value("Candidate", FocalRule::Candidate);

  py::class_<VelocityEstimatorParams>(m, "VelocityEstimatorParams")
      .def(py::init<>())
      .def_readwrite("flocking", &VelocityEstimatorParams::flocking)
      .def_readwrite("q1", &VelocityEstimatorParams::q1)
      .def_readwrite("q2", &VelocityEstimatorParams::q2)
      .def_readwrite("dt_model", &VelocityEstimatorParams::dt_model)
      .def_readwrite("focal_rule", &VelocityEstimatorParams::focal_rule)
      .def_readwrite("limit_acceleration", &VelocityEstimatorParams::limit_acceleration)
      .def_readwrite("model_sigma", &VelocityEstimatorParams::model_sigma)
      .def_readwrite("spread_covariance", &VelocityEstimatorParams::spread_covariance)
      .def_readwrite("initial_sigma", &VelocityEstimatorParams::initial_sigma)
      .def_readwrite("max_gap", &VelocityEstimatorParams::max_gap)
      .def_readwrite("self_id", &VelocityEstimatorParams::self_id)
      .def("validate", &VelocityEstimatorParams::validate);

  // Flat structure-of-arrays batch; shapes and dtypes are checked by swarmfly/velocity.py,
  // sizes once more here; values in C++ (std::invalid_argument -> ValueError).
  py::class_<VelocityEstimatorBatch>(m, "VelocityEstimatorBatch")
      .def(py::init<const VelocityEstimatorParams&, std::size_t>(), py::arg("params"),
           py::arg("n_agents"))
      .def(
          "step",
          [](VelocityEstimatorBatch& b, double t, IArray agent, IArray ids, CArray p, CArray v,
             CArray p_cov, std::optional<CArray> v_cov, CArray v_self, CArray goal_rel,
             BArray goal_is_target) {
            const std::size_t n_obs = static_cast<std::size_t>(agent.size());
            const std::size_t n = b.n_agents();
            need(static_cast<std::size_t>(ids.size()) == n_obs, "obs_id", "must have shape (m,)");
            need(static_cast<std::size_t>(p.size()) == 2 * n_obs, "obs_p",
                 "must have shape (m, 2)");
            need(static_cast<std::size_t>(v.size()) == 2 * n_obs, "obs_v",
                 "must have shape (m, 2)");
            need(static_cast<std::size_t>(p_cov.size()) == 4 * n_obs, "obs_p_cov",
                 "must have shape (m, 2, 2)");
            need(!v_cov || static_cast<std::size_t>(v_cov->size()) == 4 * n_obs, "obs_v_cov",
                 "must have shape (m, 2, 2)");
            need(static_cast<std::size_t>(v_self.size()) == 2 * n, "v_self",
                 "must have shape (n_agents, 2)");
            need(static_cast<std::size_t>(goal_rel.size()) == 2 * n, "goal_rel",
                 "must have shape (n_agents, 2)");
            need(static_cast<std::size_t>(goal_is_target.size()) == n, "goal_is_target",
                 "must have shape (n_agents,)");
            const std::int64_t* ap = agent.data();
            const std::int64_t* ip = ids.data();
            const double* pp = p.data();
            const double* vp = v.data();
            const double* cp = p_cov.data();
            const double* vcp = v_cov ? v_cov->data() : nullptr;
            const double* sp = v_self.data();
            const double* gp = goal_rel.data();
            const std::uint8_t* tp = goal_is_target.data();
            std::vector<double> vo, ro, vdo;
            std::vector<std::int32_t> no;
            std::vector<std::uint8_t> fo;
            {
              py::gil_scoped_release release;
              b.step(t, n_obs, ap, ip, pp, vp, cp, vcp, sp, gp, tp, vo, ro, vdo, no, fo);
            }
            const auto sm = static_cast<py::ssize_t>(n_obs);
            py::array_t<double> v_arr({sm, py::ssize_t{2}});
            std::copy(vo.begin(), vo.end(), v_arr.mutable_data());
            py::array_t<double> r_arr({sm, py::ssize_t{2}, py::ssize_t{2}});
            std::copy(ro.begin(), ro.end(), r_arr.mutable_data());
            py::array_t<double> vd_arr({sm, py::ssize_t{2}});
            std::copy(vdo.begin(), vdo.end(), vd_arr.mutable_data());
            py::array_t<std::int32_t> n_arr(sm);
            std::copy(no.begin(), no.end(), n_arr.mutable_data());
            py::array_t<std::uint8_t> f_arr(sm);
            std::copy(fo.begin(), fo.end(), f_arr.mutable_data());
            return py::make_tuple(v_arr, r_arr, vd_arr, n_arr, f_arr);
          },
          py::arg("t"), py::arg("obs_agent"), py::arg("obs_id"), py::arg("obs_p"), py::arg("obs_v"),
          py::arg("obs_p_cov"), py::arg("obs_v_cov"), py::arg("v_self"), py::arg("goal_rel"),
          py::arg("goal_is_target"))
      .def("n_agents", &VelocityEstimatorBatch::n_agents)
      .def(
          "ids", [](const VelocityEstimatorBatch& b, std::size_t a) { return b.agent(a).ids(); },
          py::arg("agent"))
      .def("reset", &VelocityEstimatorBatch::reset);

  // Algorithm 1's control-law part for one focal UAV and one oUAV i (no eq:ve, no state):
  // returns (v_d^i, ids of N^i as passed to flocking_command, focal_added).
  m.def(
      "velocity_desired",
      [](const VelocityEstimatorParams& prm, IArray ids, CArray p, CArray v, CArray cov,
         std::size_t i, const Vec2& v_self, const Vec2& goal_rel, bool goal_is_target) {
        prm.validate();
        const std::vector<NeighbourEstimate> obs = single_obs(ids, p, v, cov);
        VelocityEstimator(prm).check_inputs(0.0, obs, v_self, goal_rel, nullptr);
        need(i < obs.size(), "i", "must index obs (" + std::to_string(obs.size()) + " rows)");
        const std::vector<int> nf = select_neighbours(prm.flocking, obs);
        bool added = false;
        const Vec2 vd = VelocityEstimator::desired_velocity(prm, obs, nf, i, v_self, goal_rel,
                                                            goal_is_target, &added);
        std::vector<std::int64_t> nb_ids;
        for (const NeighbourEstimate& e :
             VelocityEstimator::neighbourhood_of(prm, obs, nf, i, v_self))
          nb_ids.push_back(e.id);
        return py::make_tuple(vd, nb_ids, added);
      },
      py::arg("params"), py::arg("obs_id"), py::arg("obs_p"), py::arg("obs_v"), py::arg("obs_cov"),
      py::arg("i"), py::arg("v_self"), py::arg("goal_rel"), py::arg("goal_is_target"));

  py::class_<FirstOrderFitOptions>(m, "FirstOrderFitOptions")
      .def(py::init<>())
      .def_readwrite("min_equations", &FirstOrderFitOptions::min_equations)
      .def_readwrite("min_reciprocal_condition", &FirstOrderFitOptions::min_reciprocal_condition)
      .def_readwrite("max_iterations", &FirstOrderFitOptions::max_iterations)
      .def_readwrite("q1_initial", &FirstOrderFitOptions::q1_initial)
      .def_readwrite("q2_initial", &FirstOrderFitOptions::q2_initial)
      .def("validate", &FirstOrderFitOptions::validate);

  // v_e, v_d: lists of (n_j, 2) float64 arrays (converted to Eigen before the GIL is released).
  m.def(
      "fit_first_order",
      [](const std::vector<VelocitySeries>& v_e, const std::vector<VelocitySeries>& v_d,
         const FirstOrderFitOptions& options) {
        FirstOrderFit f;
        {
          py::gil_scoped_release release;
          f = fit_first_order(v_e, v_d, options);
        }
        return fit_dict(f);
      },
      py::arg("v_e"), py::arg("v_d"), py::arg("options"));
}

}  // namespace swarmfly::py_bindings
