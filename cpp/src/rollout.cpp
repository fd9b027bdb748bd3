// Perfect-sensing closed-loop rollout of the Vásárhelyi baseline; see vasarhelyi.hpp.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "swarmfly/cell_grid.hpp"
#include "swarmfly/check.hpp"
#include "swarmfly/vasarhelyi.hpp"

namespace swarmfly {

namespace {

// Every unordered pair of agents of `g` in the same or adjacent cells exactly once: f(i, j).
template <typename F>
void for_each_pair(const CellGrid& g, F&& f) {
  const std::int64_t nx = g.nx, ny = g.ny;
  const std::vector<int>& start = g.start;
  const std::vector<int>& agent = g.agent;
  for (std::int64_t cy = 0; cy < ny; ++cy)
    for (std::int64_t cx = 0; cx < nx; ++cx) {
      const std::int64_t c = cy * nx + cx;
      const int a0 = start[c], a1 = start[c + 1];
      if (a0 == a1) continue;
      // the own cell (pairs within it once), then the forward half of the neighbours:
      // (cx+1, cy) and the three cells of the row above (cx-1 .. cx+1, cy+1)
      for (int a = a0; a < a1; ++a) {
        const int i = agent[a];
        for (int b = a + 1; b < a1; ++b) f(i, agent[b]);
        if (cx + 1 < nx)
          for (int b = start[c + 1]; b < start[c + 2]; ++b) f(i, agent[b]);
        if (cy + 1 < ny) {
          const std::int64_t lo = (cy + 1) * nx + std::max<std::int64_t>(cx - 1, 0);
          const std::int64_t hi = (cy + 1) * nx + std::min<std::int64_t>(cx + 1, nx - 1);
          for (int b = start[lo]; b < start[hi + 1]; ++b) f(i, agent[b]);
        }
      }
    }
}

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
  check_period("dt", dt);  // dt = 1e300 had flown to 6e300 m with a zero final velocity
  check_period("tau", tau);
  const std::size_t per_world = 2 * static_cast<std::size_t>(n_agents);
  const std::size_t total = per_world * static_cast<std::size_t>(n_worlds);
  // The flocking law's bound (check.hpp): beyond 1e150 a squared norm overflows.
  for (std::size_t i = 0; i < total; ++i) {
    check_magnitude("p", p[i]);
    check_magnitude("v", v[i]);
  }
  for (int b = 0; b < 2 * n_worlds; ++b) check_magnitude("goal", goal[b]);

  const double alpha = 1.0 - std::exp(-dt / tau);
  const double r2 = prm.interaction_radius * prm.interaction_radius;
  std::vector<double> cmd(per_world), rep(per_world), frict(per_world);
  CellGrid grid;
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
      // Pair terms once per unordered pair: both are odd in (rel, rel_v), so the partner
      // receives the negated contribution (half the work of visiting each ordered pair).
      std::fill(rep.begin(), rep.end(), 0.0);
      std::fill(frict.begin(), frict.end(), 0.0);
      auto interact = [&](int i, int j) {
        const Vec2 rel(pw[2 * j] - pw[2 * i], pw[2 * j + 1] - pw[2 * i + 1]);
        const double d2 = rel.squaredNorm();
        if (d2 > r2 || d2 <= 1e-18) return;
        const Vec2 rel_v(vw[2 * j] - vw[2 * i], vw[2 * j + 1] - vw[2 * i + 1]);
        Vec2 dr = Vec2::Zero(), df = Vec2::Zero();
        vasarhelyi_pair_terms(prm, rel, rel_v, std::sqrt(d2), dr, df);
        rep[2 * i] += dr.x();
        rep[2 * i + 1] += dr.y();
        rep[2 * j] -= dr.x();
        rep[2 * j + 1] -= dr.y();
        frict[2 * i] += df.x();
        frict[2 * i + 1] += df.y();
        frict[2 * j] -= df.x();
        frict[2 * j + 1] -= df.y();
      };
      if (use_grid) {
        grid.build(pw, n_agents, prm.interaction_radius);
        for_each_pair(grid, interact);
      } else {
        for (int i = 0; i < n_agents; ++i)
          for (int j = i + 1; j < n_agents; ++j) interact(i, j);
      }
      for (int i = 0; i < n_agents; ++i) {
        const Vec2 pi(pw[2 * i], pw[2 * i + 1]), vi(vw[2 * i], vw[2 * i + 1]);
        Vec2 dir;
        const double speed = vasarhelyi_self_propulsion(prm, g - pi, vi, dir);
        const Vec2 c = vasarhelyi_limit(prm, speed * dir + Vec2(rep[2 * i], rep[2 * i + 1]) +
                                                 Vec2(frict[2 * i], frict[2 * i + 1]));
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
