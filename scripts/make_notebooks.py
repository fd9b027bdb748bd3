"""Write the walkthrough notebooks from the cell sources below (keeps them reviewable as code).

Usage: python scripts/make_notebooks.py
"""

from __future__ import annotations

from pathlib import Path

import nbformat

ROOT = Path(__file__).resolve().parents[1]

FILTER_BANK = [
    (
        "md",
        """# The neighbour filter bank (the paper's *Data collector*)

Every UAV keeps one linear Kalman filter per UAV it observes (eq:model .. eq:pred of
Horyna et al. 2024): state `[x, y, vx, vy, ax, ay]`, updated with relative positions from
mutual perception and, when available, with velocities. This walkthrough tracks one
manoeuvring neighbour seen with UVDAR-like noise, with and without velocity messages,
and checks that the filter's own uncertainty is honest (NEES).""",
    ),
    (
        "code",
        """import numpy as np
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
import swarmfly

rng = np.random.default_rng(1)
dt, steps = 0.1, 400
t = np.arange(steps) * dt
# a neighbour 15 m away that weaves around its slot
truth = np.zeros((steps, 6))
truth[:, 0] = 15 + 4 * np.sin(0.3 * t)
truth[:, 1] = 3 * np.sin(0.5 * t)
truth[:, 2], truth[:, 3] = 1.2 * np.cos(0.3 * t), 1.5 * np.cos(0.5 * t)
truth[:, 4], truth[:, 5] = -0.36 * np.sin(0.3 * t), -0.75 * np.sin(0.5 * t)""",
    ),
    (
        "md",
        "UVDAR's distance error grows with distance (about 10 % radially) while its bearing is precise (about 1.2 %):",
    ),
    (
        "code",
        """def measure(rel):
    d = np.linalg.norm(rel)
    u = rel / d
    n = np.array([-u[1], u[0]])
    R = (0.10 * d) ** 2 * np.outer(u, u) + (0.012 * d) ** 2 * np.outer(n, n)
    return rng.multivariate_normal(rel, R), R

params = swarmfly.NeighbourFilterParams(process_noise=[1e-3, 1e-3, 1e-3, 1e-3, 0.3, 0.3])
results = {}
for with_velocity in (False, True):
    bank = swarmfly.NeighbourBank(params)
    est, cov = [], []
    for k in range(steps):
        z, R = measure(truth[k, :2])
        bank.update_position(1, t[k], z, R)
        if with_velocity and k > 0:
            bank.update_velocity(1, t[k], truth[k, 2:4] + rng.normal(0, 0.05, 2), np.eye(2) * 0.05**2)
        est.append(bank.state(1))
        cov.append(bank.covariance(1))
    results[with_velocity] = np.array(est), np.array(cov)
    print("velocity messages" if with_velocity else "positions only   ", bank.stats)""",
    ),
    (
        "code",
        """fig, ax = plt.subplots(1, 2, figsize=(10, 3.5))
for with_velocity, (est, _cov) in results.items():
    label = "with velocities" if with_velocity else "positions only"
    ax[0].plot(t, np.linalg.norm(est[:, :2] - truth[:, :2], axis=1), label=label)
    ax[1].plot(t, np.linalg.norm(est[:, 2:4] - truth[:, 2:4], axis=1), label=label)
ax[0].set(xlabel="t [s]", ylabel="position error [m]")
ax[1].set(xlabel="t [s]", ylabel="velocity error [m/s]")
ax[0].legend()
fig.tight_layout()""",
    ),
    (
        "md",
        "A consistent filter's NEES follows a chi-square distribution with 6 degrees of freedom (mean 6):",
    ),
    (
        "code",
        """from scipy.stats import chi2

for with_velocity, (est, cov) in results.items():
    err = truth - est
    nees = np.einsum("ki,kij,kj->k", err, np.linalg.inv(cov), err)[50:]
    lo, hi = chi2.ppf([0.025, 0.975], 6)
    inside = np.mean((nees > lo) & (nees < hi))
    print(f"{'with velocities' if with_velocity else 'positions only':16s} mean NEES {nees.mean():.2f}, inside 95% band {inside:.0%}")
    assert 2.0 < nees.mean() < 12.0""",
    ),
]


def build(cells) -> nbformat.NotebookNode:
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {
        "name": "python3",
        "display_name": "Python 3",
        "language": "python",
    }
    for kind, src in cells:
        nb.cells.append(
            nbformat.v4.new_markdown_cell(src) if kind == "md" else nbformat.v4.new_code_cell(src)
        )
    return nb


def main() -> None:
    import argparse

    # no options: --help (or a typo) prints usage instead of rewriting the notebook
    argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0]).parse_args()
    out = ROOT / "notebooks" / "01_neighbour_filter_bank.ipynb"
    nbformat.write(build(FILTER_BANK), out)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
