// Perfect-sensing closed-loop rollout of the Vásárhelyi baseline; see vasarhelyi.hpp.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "swarmfly/check.hpp"
#include "swarmfly/vasarhelyi.hpp"

namespace swarmfly {

namespace {

// Agents of one world sorted by grid cell, for neighbour queries in the 3x3 cells around.
struct Grid {
  double cell = 1.0;
  std::vector<std::int64_t> key;  // sorted cell keys
  std::vector<int> agent;         // agent index of each sorted entry

  static std::int64_t pack(std::int64_t cx, std::int64_t cy) {
    return (cx << 32) ^ (cy & 0xffffffff);
  }

  void build(const double* p, int n, double cell_size) {
    cell = cell_size;
    std::vector<std::pair<std::int64_t, int>> e(static_cast<std::size_t>(n));
    for (int i = 0; i < n; ++i)
      e[i] = {pack(static_cast<std::int64_t>(std::floor(p[2 * i] / cell)),
                   static_cast<std::int64_t>(std::floor(p[2 * i + 1] / cell))),
              i};
    std::sort(e.begin(), e.end());
    key.resize(e.size());
    agent.resize(e.size());
    for (std::size_t k = 0; k < e.size(); ++k) {
      key[k] = e[k].first;
      agent[k] = e[k].second;
    }
  }

  template <typename F>
  void for_each_near(double x, double y, F&& f) const {
    const auto cx = static_cast<std::int64_t>(std::floor(x / cell));
    const auto cy = static_cast<std::int64_t>(std::floor(y / cell));
    for (std::int64_t dx = -1; dx <= 1; ++dx)
      for (std::int64_t dy = -1; dy <= 1; ++dy) {
        const std::int64_t k = pack(cx + dx, cy + dy);
        auto lo = std::lower_bound(key.begin(), key.end(), k);
        for (auto it = lo; it != key.end() && *it == k; ++it) f(agent[it - key.begin()]);
      }
  }
};

}  // namespace

void vasarhelyi_rollout(const VasarhelyiParams& prm, int n_worlds, int n_agents, double* p,
                        double* v, const double* goal, int steps, double dt, double tau,
                        double* p_hist, int record_every, int brute_force_max) {
  prm.validate();
  if (n_worlds < 1) fail("n_worlds", "must be >= 1, got " + std::to_string(n_worlds));
  if (n_agents < 1) fail("n_agents", "must be >= 1, got " + std::to_string(n_agents));
  if (steps < 0) fail("steps", "must be >= 0, got " + std::to_string(steps));
  if (record_every < 1) fail("record_every", "must be >= 1, got " + std::to_string(record_every));
  check_positive("dt", dt);
  check_positive("tau", tau);
  const std::size_t per_world = 2 * static_cast<std::size_t>(n_agents);
  const std::size_t total = per_world * static_cast<std::size_t>(n_worlds);
  for (std::size_t i = 0; i < total; ++i) {
    check_finite("p", p[i]);
    check_finite("v", v[i]);
  }
  for (int b = 0; b < 2 * n_worlds; ++b) check_finite("goal", goal[b]);

  const double alpha = 1.0 - std::exp(-dt / tau);
  const double r2 = prm.interaction_radius * prm.interaction_radius;
  std::vector<double> cmd(per_world);
  Grid grid;
  std::size_t rec = 0;
  auto record = [&] {
    if (p_hist) std::copy(p, p + total, p_hist + total * rec++);
  };
  record();
  for (int k = 0; k < steps; ++k) {
    for (int b = 0; b < n_worlds; ++b) {
      double* pw = p + per_world * static_cast<std::size_t>(b);
      double* vw = v + per_world * static_cast<std::size_t>(b);
      const Vec2 g(goal[2 * b], goal[2 * b + 1]);
      const bool use_grid = n_agents > brute_force_max;
      if (use_grid) grid.build(pw, n_agents, prm.interaction_radius);
      for (int i = 0; i < n_agents; ++i) {
        const Vec2 pi(pw[2 * i], pw[2 * i + 1]), vi(vw[2 * i], vw[2 * i + 1]);
        Vec2 v_rep = Vec2::Zero(), v_frict = Vec2::Zero();
        auto interact = [&](int j) {
          if (j == i) return;
          const Vec2 rel(pw[2 * j] - pi.x(), pw[2 * j + 1] - pi.y());
          const double d2 = rel.squaredNorm();
          if (d2 > r2 || d2 <= 1e-18) return;
          const Vec2 rel_v(vw[2 * j] - vi.x(), vw[2 * j + 1] - vi.y());
          vasarhelyi_pair_terms(prm, rel, rel_v, std::sqrt(d2), v_rep, v_frict);
        };
        if (use_grid)
          grid.for_each_near(pi.x(), pi.y(), interact);
        else
          for (int j = 0; j < n_agents; ++j) interact(j);
        Vec2 dir;
        const double speed = vasarhelyi_self_propulsion(prm, g - pi, vi, dir);
        const Vec2 c = vasarhelyi_limit(prm, speed * dir + v_rep + v_frict);
        cmd[2 * i] = c.x();
        cmd[2 * i + 1] = c.y();
      }
      // First-order velocity response, then positions (all agents of the world at once, so the
      // order of agents does not matter).
      for (std::size_t e = 0; e < per_world; ++e) {
        vw[e] += alpha * (cmd[e] - vw[e]);
        pw[e] += vw[e] * dt;
      }
    }
    if ((k + 1) % record_every == 0) record();
  }
}

}  // namespace swarmfly
