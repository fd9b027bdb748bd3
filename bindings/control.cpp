// Bindings of the flocking controller (flocking.hpp) and the Vásárhelyi baseline
// (vasarhelyi.hpp). The batched calls take flat structure-of-arrays inputs (validated for shape
// and dtype by swarmfly/control.py), copy them into std containers, then release the GIL for
// the loop over agents.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include <string>
#include <vector>

#include "bindings.hpp"
#include "swarmfly/flocking.hpp"
#include "swarmfly/vasarhelyi.hpp"

namespace swarmfly::py_bindings {

namespace {
using CArray = py::array_t<double, py::array::c_style | py::array::forcecast>;
using IArray = py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>;
using BArray = py::array_t<bool, py::array::c_style | py::array::forcecast>;

struct Batch {
  std::size_t n = 0;  // agents
  std::size_t m = 0;  // observation rows
  std::vector<std::vector<NeighbourEstimate>> obs;
  std::vector<std::vector<std::size_t>> rows;  // input row of each per-agent obs entry
  std::vector<Vec2> goal, own_v;
  std::vector<char> is_target;
};

void need(bool ok, const std::string& field, const std::string& what) {
  if (!ok) throw std::invalid_argument(field + ": " + what);
}

// Copy the flat arrays into per-agent neighbour lists (with the GIL held).
Batch gather(IArray agent, IArray ids, CArray p, CArray v, CArray cov, CArray goal,
             BArray is_target, CArray own_v) {
  Batch b;
  b.n = static_cast<std::size_t>(goal.size() / 2);
  b.m = static_cast<std::size_t>(agent.size());
  need(static_cast<std::size_t>(goal.size()) == 2 * b.n, "goal_rel", "must have shape (n, 2)");
  need(static_cast<std::size_t>(ids.size()) == b.m, "obs_id", "must have shape (m,)");
  need(static_cast<std::size_t>(p.size()) == 2 * b.m, "obs_p", "must have shape (m, 2)");
  need(static_cast<std::size_t>(v.size()) == 2 * b.m, "obs_v", "must have shape (m, 2)");
  need(static_cast<std::size_t>(cov.size()) == 4 * b.m, "obs_cov", "must have shape (m, 2, 2)");
  need(static_cast<std::size_t>(is_target.size()) == b.n, "goal_is_target", "must have shape (n,)");
  need(static_cast<std::size_t>(own_v.size()) == 2 * b.n, "own_velocity", "must have shape (n, 2)");
  const std::int64_t* a = agent.data();
  const std::int64_t* id = ids.data();
  const double* pp = p.data();
  const double* vp = v.data();
  const double* cp = cov.data();
  const double* gp = goal.data();
  const double* op = own_v.data();
  const bool* tp = is_target.data();
  b.obs.resize(b.n);
  b.rows.resize(b.n);
  for (std::size_t r = 0; r < b.m; ++r) {
    if (a[r] < 0 || static_cast<std::size_t>(a[r]) >= b.n)  // message built only on failure
      need(false, "obs_agent",
           "entries must lie in [0, n), row " + std::to_string(r) + " is " + std::to_string(a[r]));
    NeighbourEstimate e;
    e.id = id[r];
    e.p = Vec2(pp[2 * r], pp[2 * r + 1]);
    e.v = Vec2(vp[2 * r], vp[2 * r + 1]);
    e.p_cov << cp[4 * r], cp[4 * r + 1], cp[4 * r + 2], cp[4 * r + 3];
    b.obs[a[r]].push_back(e);
    b.rows[a[r]].push_back(r);
  }
  for (std::size_t i = 0; i < b.n; ++i) {
    b.goal.emplace_back(gp[2 * i], gp[2 * i + 1]);
    b.own_v.emplace_back(op[2 * i], op[2 * i + 1]);
    b.is_target.push_back(tp[i] ? 1 : 0);
  }
  return b;
}

// Evaluate `law(i)` for each agent without the GIL, then pack the outputs into NumPy arrays.
template <typename Law>
py::dict run_batch(const Batch& b, Law law) {
  std::vector<FlockingOutput> outs(b.n);
  std::string error;
  {
    py::gil_scoped_release release;
    try {
      for (std::size_t i = 0; i < b.n; ++i) outs[i] = law(i);
    } catch (const std::invalid_argument& e) {
      error = e.what();
    }
  }
  if (!error.empty()) throw std::invalid_argument(error);
  const auto sn = static_cast<py::ssize_t>(b.n);
  const auto sm = static_cast<py::ssize_t>(b.m);
  py::array_t<double> v_d({sn, py::ssize_t{2}}), r_d({sn, py::ssize_t{2}}),
      r_d_dot({sn, py::ssize_t{2}});
  py::array_t<double> heading(sn), psi(sn), v_g(sn), target_weight(sn);
  py::array_t<bool> target_in_n(sn), speed_limited(sn), safety_active(sn), selected(sm);
  py::array_t<std::int32_t> n_selected(sn);
  py::array_t<double> weight(sm);
  py::array_t<std::int8_t> rule(sm);
  auto vd = v_d.mutable_unchecked<2>();
  auto rd = r_d.mutable_unchecked<2>();
  auto rdd = r_d_dot.mutable_unchecked<2>();
  auto hd = heading.mutable_unchecked<1>();
  auto ps = psi.mutable_unchecked<1>();
  auto vg = v_g.mutable_unchecked<1>();
  auto tw = target_weight.mutable_unchecked<1>();
  auto tin = target_in_n.mutable_unchecked<1>();
  auto sl = speed_limited.mutable_unchecked<1>();
  auto sa = safety_active.mutable_unchecked<1>();
  auto ns = n_selected.mutable_unchecked<1>();
  auto se = selected.mutable_unchecked<1>();
  auto we = weight.mutable_unchecked<1>();
  auto ru = rule.mutable_unchecked<1>();
  for (py::ssize_t r = 0; r < sm; ++r) {
    se(r) = false;
    we(r) = 0.0;
    ru(r) = -1;
  }
  for (std::size_t i = 0; i < b.n; ++i) {
    const FlockingOutput& o = outs[i];
    const auto si = static_cast<py::ssize_t>(i);
    vd(si, 0) = o.v_d.x();
    vd(si, 1) = o.v_d.y();
    rd(si, 0) = o.r_d.x();
    rd(si, 1) = o.r_d.y();
    rdd(si, 0) = o.r_d_dot.x();
    rdd(si, 1) = o.r_d_dot.y();
    hd(si) = o.heading;
    ps(si) = o.psi;
    vg(si) = o.v_g;
    tw(si) = o.target_weight;
    tin(si) = o.target_in_n;
    sl(si) = o.speed_limited;
    sa(si) = o.safety_active;
    ns(si) = static_cast<std::int32_t>(o.selected.size());
    for (std::size_t k = 0; k < o.selected.size(); ++k) {
      const auto row = static_cast<py::ssize_t>(b.rows[i][static_cast<std::size_t>(o.selected[k])]);
      se(row) = true;
      if (k < o.weights.size()) we(row) = o.weights[k];
      if (k < o.rules.size()) ru(row) = static_cast<std::int8_t>(o.rules[k]);
    }
  }
  py::dict d;
  d["v_d"] = v_d;
  d["heading"] = heading;
  d["psi"] = psi;
  d["r_d"] = r_d;
  d["r_d_dot"] = r_d_dot;
  d["v_g"] = v_g;
  d["target_in_n"] = target_in_n;
  d["target_weight"] = target_weight;
  d["speed_limited"] = speed_limited;
  d["safety_active"] = safety_active;
  d["n_selected"] = n_selected;
  d["selected"] = selected;
  d["weight"] = weight;
  d["rule"] = rule;
  return d;
}

std::vector<NeighbourEstimate> single_obs(CArray p, CArray v, CArray cov) {
  const std::size_t m = static_cast<std::size_t>(p.size() / 2);
  need(static_cast<std::size_t>(p.size()) == 2 * m, "obs_p", "must have shape (m, 2)");
  need(static_cast<std::size_t>(v.size()) == 2 * m, "obs_v", "must have shape (m, 2)");
  need(static_cast<std::size_t>(cov.size()) == 4 * m, "obs_cov", "must have shape (m, 2, 2)");
  std::vector<NeighbourEstimate> obs(m);
  for (std::size_t r = 0; r < m; ++r) {
    obs[r].id = static_cast<std::int64_t>(r);
    obs[r].p = Vec2(p.data()[2 * r], p.data()[2 * r + 1]);
    obs[r].v = Vec2(v.data()[2 * r], v.data()[2 * r + 1]);
    obs[r].p_cov << cov.data()[4 * r], cov.data()[4 * r + 1], cov.data()[4 * r + 2],
        cov.data()[4 * r + 3];
  }
  return obs;
}

}  // namespace

void bind_control(py::module_& m) {
  py::class_<FlockingParams>(m, "FlockingParams")
      .def(py::init<>())
      .def_readwrite("d_des", &FlockingParams::d_des)
      .def_readwrite("v_D", &FlockingParams::v_D)
      .def_readwrite("kp", &FlockingParams::kp)
      .def_readwrite("kv", &FlockingParams::kv)
      .def_readwrite("d_min", &FlockingParams::d_min)
      .def_readwrite("d_max", &FlockingParams::d_max)
      .def_readwrite("k_neighbours", &FlockingParams::k_neighbours)
      .def_readwrite("perception_radius", &FlockingParams::perception_radius)
      .def_readwrite("min_angular_separation_deg", &FlockingParams::min_angular_separation_deg)
      .def_readwrite("max_position_sigma", &FlockingParams::max_position_sigma)
      .def_readwrite("gabriel", &FlockingParams::gabriel)
      .def_readwrite("triangle_angle_deg", &FlockingParams::triangle_angle_deg)
      .def_property(
          "weight_form", [](const FlockingParams& p) { return static_cast<int>(p.weight_form); },
          [](FlockingParams& p, int f) { p.weight_form = static_cast<WeightForm>(f); })
      .def_readwrite("weight_kappa", &FlockingParams::weight_kappa)
      .def_readwrite("weight_rear_ratio", &FlockingParams::weight_rear_ratio)
      .def_readwrite("safety_distance", &FlockingParams::safety_distance)
      .def_readwrite("safety_gain", &FlockingParams::safety_gain)
      .def_readwrite("v_max", &FlockingParams::v_max)
      .def_readwrite("a_max", &FlockingParams::a_max)
      .def_readwrite("fov_deg", &FlockingParams::fov_deg)
      .def_readwrite("blind_margin_deg", &FlockingParams::blind_margin_deg)
      .def_readwrite("heading_radius", &FlockingParams::heading_radius)
      .def("validate", &FlockingParams::validate);

  py::class_<VasarhelyiParams>(m, "VasarhelyiParams")
      .def(py::init<>())
      .def_readwrite("v_flock", &VasarhelyiParams::v_flock)
      .def_readwrite("v_max", &VasarhelyiParams::v_max)
      .def_readwrite("r0_rep", &VasarhelyiParams::r0_rep)
      .def_readwrite("p_rep", &VasarhelyiParams::p_rep)
      .def_readwrite("r0_frict", &VasarhelyiParams::r0_frict)
      .def_readwrite("C_frict", &VasarhelyiParams::C_frict)
      .def_readwrite("v_frict", &VasarhelyiParams::v_frict)
      .def_readwrite("p_frict", &VasarhelyiParams::p_frict)
      .def_readwrite("a_frict", &VasarhelyiParams::a_frict)
      .def_readwrite("goal_weight", &VasarhelyiParams::goal_weight)
      .def_readwrite("d_min", &VasarhelyiParams::d_min)
      .def_readwrite("d_max", &VasarhelyiParams::d_max)
      .def_readwrite("interaction_radius", &VasarhelyiParams::interaction_radius)
      .def_readwrite("fov_deg", &VasarhelyiParams::fov_deg)
      .def_readwrite("blind_margin_deg", &VasarhelyiParams::blind_margin_deg)
      .def("validate", &VasarhelyiParams::validate);

  // After VasarhelyiParams: its signature names the type (registered before it, the
  // signature and the stub had said `params: ...`).
  m.def(
      "vasarhelyi_rollout",
      [](const VasarhelyiParams& prm, CArray p0, CArray v0, CArray goal, int steps, double dt,
         double tau, int record_every, int brute_force_max) {
        need(p0.ndim() == 3 && p0.shape(2) == 2, "p0", "must have shape (B, N, 2)");
        const auto B = p0.shape(0), N = p0.shape(1);
        need(v0.ndim() == 3 && v0.shape(0) == B && v0.shape(1) == N && v0.shape(2) == 2, "v0",
             "must have the shape of p0");
        need(goal.ndim() == 2 && goal.shape(0) == B && goal.shape(1) == 2, "goal",
             "must have shape (B, 2)");
        need(record_every >= 1, "record_every", "must be >= 1");
        need(steps >= 0, "steps", "must be >= 0");
        py::array_t<double> p({B, N, py::ssize_t{2}}), v({B, N, py::ssize_t{2}});
        std::copy(p0.data(), p0.data() + p0.size(), p.mutable_data());
        std::copy(v0.data(), v0.data() + v0.size(), v.mutable_data());
        const py::ssize_t n_rec = steps / record_every + 1;
        py::array_t<double> hist({n_rec, B, N, py::ssize_t{2}});
        double* pp = p.mutable_data();
        double* vp = v.mutable_data();
        double* hp = hist.mutable_data();
        const double* gp = goal.data();
        {
          py::gil_scoped_release release;
          vasarhelyi_rollout(prm, static_cast<int>(B), static_cast<int>(N), pp, vp, gp, steps, dt,
                             tau, hp, record_every, brute_force_max);
        }
        return py::make_tuple(hist, v);
      },
      py::arg("params"), py::arg("p0"), py::arg("v0"), py::arg("goal"), py::arg("steps"),
      py::arg("dt"), py::arg("tau"), py::arg("record_every") = 1, py::arg("brute_force_max") = 32);

  m.def(
      "flocking_batch",
      [](const FlockingParams& prm, IArray agent, IArray ids, CArray p, CArray v, CArray cov,
         CArray goal, BArray is_target) {
        prm.validate();
        CArray own(std::vector<py::ssize_t>{goal.size() / 2, 2});
        std::fill(own.mutable_data(), own.mutable_data() + own.size(), 0.0);
        const Batch b = gather(agent, ids, p, v, cov, goal, is_target, own);
        return run_batch(b, [&](std::size_t i) {
          return flocking_command_prevalidated(prm, b.obs[i], b.goal[i], b.is_target[i] != 0);
        });
      },
      py::arg("params"), py::arg("obs_agent"), py::arg("obs_id"), py::arg("obs_p"),
      py::arg("obs_v"), py::arg("obs_cov"), py::arg("goal_rel"), py::arg("goal_is_target"));

  m.def(
      "vasarhelyi_batch",
      [](const VasarhelyiParams& prm, IArray agent, IArray ids, CArray p, CArray v, CArray cov,
         CArray goal, BArray is_target, CArray own_v) {
        prm.validate();
        const Batch b = gather(agent, ids, p, v, cov, goal, is_target, own_v);
        return run_batch(b, [&](std::size_t i) {
          return vasarhelyi_command_prevalidated(prm, b.obs[i], b.goal[i], b.own_v[i],
                                                 b.is_target[i] != 0);
        });
      },
      py::arg("params"), py::arg("obs_agent"), py::arg("obs_id"), py::arg("obs_p"),
      py::arg("obs_v"), py::arg("obs_cov"), py::arg("goal_rel"), py::arg("goal_is_target"),
      py::arg("own_velocity"));

  m.def(
      "select_neighbours",
      [](const FlockingParams& prm, CArray p, CArray v, CArray cov) {
        return select_neighbours(prm, single_obs(p, v, cov));
      },
      py::arg("params"), py::arg("obs_p"), py::arg("obs_v"), py::arg("obs_cov"));
  m.def("group_speed", &group_speed, py::arg("params"), py::arg("r"));
  m.def("neighbour_weights", &neighbour_weights, py::arg("params"), py::arg("phi"), py::arg("psi"));
  m.def("blind_spot_heading", &blind_spot_heading, py::arg("preferred"), py::arg("bearings"),
        py::arg("fov_deg"), py::arg("margin_deg"));
  m.def("limit_acceleration", &limit_acceleration, py::arg("params"), py::arg("v_prev"),
        py::arg("v_new"), py::arg("dt"));
  m.def("braking_curve", &braking_curve, py::arg("r"), py::arg("a"), py::arg("p"));
  m.def("wrap_angle", &wrap_angle, py::arg("a"));
}

}  // namespace swarmfly::py_bindings
