// Agents of one world counting-sorted into square cells: the neighbour search shared by the
// sensor suite's pair search (sensors.cpp) and the Vásárhelyi rollout (rollout.cpp).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <vector>

namespace swarmfly {

/// n agents (positions xy interleaved) counting-sorted into a grid of square cells of side
/// >= radius, so that every agent within radius of another lies in the other's cell or one of
/// its 8 neighbours. Cells are numbered row by row (c = cy * nx + cx), so the cells
/// (cx .. cx + 1, cy) form one contiguous range of the sorted order; within a cell the agents
/// keep increasing index. The side grows when the swarm is spread out, so that the grid never
/// holds more than 4 n + 1024 cells (memory linear in n). Reused between builds: no
/// allocation once grown.
struct CellGrid {
  double x0 = 0.0, y0 = 0.0, cell = 1.0;
  std::int64_t nx = 1, ny = 1;
  std::vector<int> start;             ///< (nx * ny + 1) offsets into `agent`
  std::vector<int> agent;             ///< agent indices sorted by cell
  std::vector<std::int64_t> cell_of;  ///< the cell of each agent

  void build(const double* p, int n, double radius) {
    double lx = p[0], hx = p[0], ly = p[1], hy = p[1];
    // min / max skip a NaN, whose cell index had then been a NaN cast to int64.
    bool finite = std::isfinite(p[0]) & std::isfinite(p[1]);
    for (int i = 1; i < n; ++i) {
      lx = std::min(lx, p[2 * i]);
      hx = std::max(hx, p[2 * i]);
      ly = std::min(ly, p[2 * i + 1]);
      hy = std::max(hy, p[2 * i + 1]);
      finite &= std::isfinite(p[2 * i]) & std::isfinite(p[2 * i + 1]);
    }
    if (!finite) throw std::invalid_argument("p: positions must be finite");
    // A span beyond the double range has no cell size: the doubling below had looped.
    if (!std::isfinite(hx - lx) || !std::isfinite(hy - ly))
      throw std::invalid_argument("p: positions must lie within 1e308 of each other");
    const double max_cells = 4.0 * n + 1024.0;
    cell = std::max({radius, 1e-9, std::sqrt((hx - lx) * (hy - ly) / max_cells)});
    // The area bound can still leave too many cells for a thin strip. Counted in doubles
    // and converted only once bounded: an agent 3e20 m away had overflowed the int64 count.
    while (std::floor((hx - lx) / cell + 1.0) * std::floor((hy - ly) / cell + 1.0) > max_cells)
      cell *= 2.0;
    nx = static_cast<std::int64_t>((hx - lx) / cell) + 1;
    ny = static_cast<std::int64_t>((hy - ly) / cell) + 1;
    x0 = lx;
    y0 = ly;
    start.assign(static_cast<std::size_t>(nx * ny + 1), 0);
    cell_of.resize(static_cast<std::size_t>(n));
    for (int i = 0; i < n; ++i) {
      const auto cx = static_cast<std::int64_t>((p[2 * i] - x0) / cell);
      const auto cy = static_cast<std::int64_t>((p[2 * i + 1] - y0) / cell);
      cell_of[static_cast<std::size_t>(i)] = cy * nx + cx;
      ++start[static_cast<std::size_t>(cy * nx + cx + 1)];
    }
    for (std::size_t c = 1; c < start.size(); ++c) start[c] += start[c - 1];
    agent.resize(static_cast<std::size_t>(n));
    fill_.assign(start.begin(), start.end() - 1);
    for (int i = 0; i < n; ++i)
      agent[static_cast<std::size_t>(fill_[static_cast<std::size_t>(cell_of[i])]++)] = i;
  }

 private:
  std::vector<int> fill_;
};

}  // namespace swarmfly
