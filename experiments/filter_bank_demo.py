"""Neighbour filter bank on simulated neighbour tracks: accuracy and NEES.

Five neighbours manoeuvre around a focal UAV for 60 s; mutual perception gives their
relative positions at 10 Hz with distance-dependent noise (radial 10 % of distance,
lateral 1.2 %, as UVDAR with three markers visible) and 5 % dropouts; in the
"with velocities" scenario their velocities also arrive at 10 Hz (communication).
Prints RMS errors, the mean NEES and the share of samples whose NEES lies in the 95 %
chi-square(6) interval of one sample, and what they say: "conservative" when the mean NEES is
below 6 (the covariance is larger than the error: this hand-set Q errs on the safe side),
"optimistic" above it. ``swarmfly.tune_neighbour_filter`` fits a consistent Q and R
(experiments/tune_filters.py, docs/model/tuning.md).

Usage: python experiments/filter_bank_demo.py [--runs 40] [--seed 0]
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy.stats import chi2

import swarmfly


def neighbour_truth(rng: np.random.Generator, t: np.ndarray) -> np.ndarray:
    """(steps, 6) truth of one neighbour relative to the focal UAV: it holds a slot 8-20 m
    away and manoeuvres around it (two sinusoids per axis, up to ~1.5 m/s^2)."""
    slot = rng.uniform(8, 20, 2) * rng.choice([-1, 1], 2)
    x = np.zeros((t.size, 6))
    x[:, :2] = slot
    for _ in range(2):
        amp = rng.uniform(1.0, 5.0, 2)
        w = rng.uniform(0.1, 0.5, 2)
        ph = rng.uniform(0, 2 * np.pi, 2)
        arg = w * t[:, None] + ph
        x[:, :2] += amp * np.sin(arg)
        x[:, 2:4] += amp * w * np.cos(arg)
        x[:, 4:] += -amp * w**2 * np.sin(arg)
    return x


def uvdar_like(rng: np.random.Generator, rel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Measured relative positions (m, 2) and covariances (m, 2, 2): radial 0.10 d,
    lateral 0.012 d."""
    d = np.linalg.norm(rel, axis=1)
    u = rel / d[:, None]
    n = np.stack([-u[:, 1], u[:, 0]], axis=1)
    R = (0.10 * d)[:, None, None] ** 2 * np.einsum("ki,kj->kij", u, u) + (0.012 * d)[
        :, None, None
    ] ** 2 * np.einsum("ki,kj->kij", n, n)
    L = np.linalg.cholesky(R)
    return rel + np.einsum("kij,kj->ki", L, rng.standard_normal(rel.shape)), R


def run(rng, params, with_velocity, steps=600, dt=0.1, n_nb=5):
    t = np.arange(steps) * dt
    truth = np.stack([neighbour_truth(rng, t) for _ in range(n_nb)], axis=1)  # (steps, n_nb, 6)
    k, i = np.meshgrid(np.arange(steps), np.arange(n_nb), indexing="ij")
    k, i = k.ravel(), i.ravel()
    seen = rng.random(k.size) > 0.05  # 5 % dropouts
    kp, ip = k[seen], i[seen]
    zp, Rp = uvdar_like(rng, truth[kp, ip, :2])
    parts = [(kp, ip, np.zeros(kp.size, np.int8), zp, Rp)]
    if with_velocity:
        kv, iv = k[k > 0], i[k > 0]
        zv = truth[kv, iv, 2:4] + rng.normal(0, 0.05, (kv.size, 2))
        parts.append(
            (kv, iv, np.ones(kv.size, np.int8), zv, np.tile(np.eye(2) * 0.05**2, (kv.size, 1, 1)))
        )
    kk, ii, kind, z, R = (np.concatenate(c) for c in zip(*parts))
    order = np.lexsort((kind, kk))  # by time; position before velocity at the same stamp
    kk, ii = kk[order], ii[order]
    log = dict(t=t[kk], uav_id=ii, kind=kind[order], z=z[order], R=R[order])
    out = swarmfly.replay(params, log)
    ok = np.isfinite(out.state[:, 0]) & (log["t"] > 5.0)  # after a 5 s burn-in
    err = truth[kk, ii][ok] - out.state[ok]
    nees = np.einsum("ki,kij,kj->k", err, np.linalg.inv(out.covariance[ok]), err)
    return err, nees, out.stats


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if args.runs < 1:
        ap.error(f"--runs: must be >= 1, got {args.runs}")
    if args.seed < 0:
        ap.error(f"--seed: must be >= 0 (a NumPy seed), got {args.seed}")
    params = swarmfly.NeighbourFilterParams(
        process_noise=np.array([1e-3, 1e-3, 1e-3, 1e-3, 0.1, 0.1])
    )
    lo, hi = chi2.ppf([0.025, 0.975], df=6)
    print(
        f"Neighbour filter bank, {args.runs} runs x 5 neighbours x 60 s, UVDAR-like noise at 10 Hz"
    )
    print(
        f"{'scenario':18s} {'RMS pos [m]':>11s} {'RMS vel [m/s]':>13s} {'mean NEES':>9s} "
        f"{'NEES in 95%':>11s} {'gated':>6s}  verdict"
    )
    for name, with_v in (("positions only", False), ("with velocities", True)):
        rng = np.random.default_rng(args.seed)
        errs, neess, gated = [], [], 0
        for _ in range(args.runs):
            e, n, s = run(rng, params, with_v)
            errs.append(e)
            neess.append(n)
            gated += s.gated
        e, n = np.concatenate(errs), np.concatenate(neess)
        rms_p = np.sqrt(np.mean(np.sum(e[:, :2] ** 2, 1)))
        rms_v = np.sqrt(np.mean(np.sum(e[:, 2:4] ** 2, 1)))
        inside = np.mean((n >= lo) & (n <= hi))
        # the mean of N independent chi-square(6) samples lies in this interval 95 % of the time
        # (the samples of one track are correlated, so it is narrower than the truth: a hint)
        m_lo, m_hi = chi2.ppf([0.025, 0.975], df=6 * n.size) / n.size
        verdict = (
            "conservative" if n.mean() < m_lo else "optimistic" if n.mean() > m_hi else "consistent"
        )
        print(
            f"{name:18s} {rms_p:11.3f} {rms_v:13.3f} {n.mean():9.2f} {inside:11.1%} {gated:6d}"
            f"  {verdict}"
        )
    print(f"(NEES of a consistent 6-state filter: mean 6, 95% of samples in [{lo:.2f}, {hi:.2f}])")


if __name__ == "__main__":
    main()
