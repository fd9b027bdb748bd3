"""Reproduce the "exploration run" figures of docs/model/tuning.md (Q/R tuning by NEES).

The doc's exploration figures, recomputed with the public API
(``swarmfly.simulate_linear_runs``, ``tune_neighbour_filter``, ``evaluate_consistency``);
one printed line per figure:

1. NIS mode with 2 and with 10 whiteness lags on the Gaussian test data (50 training runs
   of 200 steps, start Q, R x 0.1, log-ratio residuals): held-out NEES inside.
2. NIS mode on more data: 100 training runs of 250 steps with 20 and 10 lags (seeds 7, 9,
   10) and the 40 training runs of 150 steps with 10 lags (seeds 7, 8, 9): held-out NEES
   inside, NIS inside and the largest error of R.
3. NEES mode on the setup of the doc's Figures table for seeds 8 and 9 (and 7, the table's
   row), from both starts (Q, R x 0.1 and x 10).
4. UVDAR data of ``experiments/tune_filters.py`` with the observer's yaw-rate sigma lowered
   from 0.1 to 0.02 rad/s: defaults -> NEES-mode tuning (``--quick`` and full), and on the
   slower-turning data set the other objectives (Cauchy loss per run, at the tuner's default
   ``loss_scale`` 2 and at 1, the robust-loss test's; log-ratio
   residuals; ``r_model="diagonal"``), all in NEES mode from the run's wrong start.

The Gaussian data are those of ``tests/python/test_tuning.py``: q = [0.02, 0.05, 0.1, 0.2,
1.0, 0.5], R = diag(0.25, 0.09), dt = 0.1 s, initial covariance ones; for seed s one
generator ``default_rng(s)`` draws 40 training runs of 150 steps and then the 100 held-out
runs of 300 steps (the tests' ``gaussian`` fixture), and a longer NIS-mode training set is
drawn from a fresh ``default_rng(s)`` (as the test of NIS mode does). Burn-in 10 steps.

Usage::

    .venv/bin/python experiments/tuning_study.py            # everything
    .venv/bin/python experiments/tuning_study.py --only 1,2,3
    .venv/bin/python experiments/tuning_study.py --only 4 --quick

``--quick`` only affects figure 4: the ``tune_filters.py --quick`` data set (40 / 60 runs of
120 steps) instead of the full one (100 / 100 runs of 300 steps), and then the other
objectives run on the quick data set (the doc's figures for them are of the full one).
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import NDArray

import swarmfly as sf

REPO = Path(__file__).resolve().parents[1]
TUNE_FILTERS = REPO / "experiments" / "tune_filters.py"

Q_TRUE = np.array([0.02, 0.05, 0.1, 0.2, 1.0, 0.5])
R_TRUE = np.array([0.25, 0.09])
P0 = np.ones(6)
N_TRAIN, N_STEPS, N_TEST, N_TEST_STEPS = 40, 150, 100, 300

Log = tuple[sf.TuningLog, NDArray[np.float64]]


# ---- the Gaussian test data (copied from tests/python/test_tuning.py) -------------------------


@dataclass(frozen=True)
class Gaussian:
    """The tests' ``gaussian`` fixture for one seed: training and held-out runs, true params."""

    train: Log
    test: Log
    true: sf.NoiseParams


def gaussian(seed: int) -> Gaussian:
    """40 training runs of 150 steps, then 100 held-out runs of 300 steps, one generator."""
    rng = np.random.default_rng(seed)
    train = sf.simulate_linear_runs(
        Q_TRUE, R_TRUE, n_runs=N_TRAIN, n_steps=N_STEPS, initial_covariance=P0, rng=rng
    )
    test = sf.simulate_linear_runs(
        Q_TRUE, R_TRUE, n_runs=N_TEST, n_steps=N_TEST_STEPS, initial_covariance=P0, rng=rng
    )
    return Gaussian(train, test, sf.NoiseParams(Q_TRUE, R_TRUE, P0))


def nis_training_log(n_runs: int, n_steps: int, seed: int) -> sf.TuningLog:
    """A separate NIS-mode training log from a fresh ``default_rng(seed)`` (no truth used)."""
    log, _ = sf.simulate_linear_runs(
        Q_TRUE,
        R_TRUE,
        n_runs=n_runs,
        n_steps=n_steps,
        initial_covariance=P0,
        rng=np.random.default_rng(seed),
    )
    return log


def r_error(res: sf.TuningResult) -> float:
    """Largest relative error of the tuned position R, max |R / R_true - 1|."""
    return float(np.abs(res.params.measurement_noise[0] / R_TRUE - 1).max())


def ceres(res: sf.TuningResult) -> str:
    """Termination and iterations of the solve."""
    return f"{res.summary.termination}, {res.summary.iterations} it"


def pct(x: float) -> str:
    """A fraction as a percentage with one decimal."""
    return f"{100 * x:.1f} %"


def nis_case(
    g: Gaussian, log: sf.TuningLog, lags: int, **options: Any
) -> tuple[sf.TuningResult, sf.ConsistencyStats]:
    """NIS-mode tuning of ``log`` from Q, R x 0.1, evaluated on the held-out runs of ``g``."""
    start = g.true.scaled(q=0.1, r=0.1)
    res = sf.tune_neighbour_filter(log, None, start, mode="nis", whiteness_lags=lags, **options)
    return res, sf.evaluate_consistency(*g.test, res.params)


# ---- the figures ----------------------------------------------------------------------------


def figure_1() -> None:
    """NIS mode, 2 vs 10 lags: 50 x 200 training runs, start x 0.1, log-ratio residuals."""
    g = gaussian(7)
    log = nis_training_log(50, 200, seed=7)
    for lags in (2, 10):
        res, held = nis_case(g, log, lags, statistic="log_ratio")
        print(
            f"1. NIS mode, {lags} lags: held-out NEES inside {pct(held.nees_fraction_inside)}"
            f"; NIS inside {pct(held.nis_fraction_inside)}, R within "
            f"{pct(r_error(res))}, {ceres(res)}"
        )


def figure_2() -> None:
    """NIS mode on 100 x 250 runs (20 and 10 lags) and on the 40 x 150 training runs."""
    cases = [
        ("100 x 250 runs, 20 lags", 20, (7, 9, 10)),
        ("100 x 250 runs, 10 lags", 10, (7, 9, 10)),
        ("40 x 150 runs, 10 lags", 10, (7, 8, 9)),
    ]
    cache: dict[int, Gaussian] = {}
    for label, lags, seeds in cases:
        for seed in seeds:
            g = cache.setdefault(seed, gaussian(seed))
            log = nis_training_log(100, 250, seed) if label.startswith("100") else g.train[0]
            res, held = nis_case(g, log, lags)
            print(
                f"2. NIS mode, {label}, seed {seed}: held-out NEES inside "
                f"{pct(held.nees_fraction_inside)}; NIS inside "
                f"{pct(held.nis_fraction_inside)}, R within {pct(r_error(res))}, {ceres(res)}"
            )


def figure_3() -> None:
    """NEES mode on the Figures table's setup (40 x 150 runs), seeds 8 and 9 (7: the table)."""
    for seed in (7, 8, 9):
        g = gaussian(seed)
        for factor in (0.1, 10.0):
            res = sf.tune_neighbour_filter(*g.train, g.true.scaled(q=factor, r=factor), mode="nees")
            held = sf.evaluate_consistency(*g.test, res.params)
            ratio = res.params.measurement_noise[0] / R_TRUE
            print(
                f"3. NEES mode, seed {seed}, start x {factor:g}: held-out NEES inside "
                f"{pct(held.nees_fraction_inside)} (mean {held.nees_mean:.2f}), R within "
                f"{pct(r_error(res))} (R / R_true {ratio[0]:.3f}, {ratio[1]:.3f}), "
                f"{ceres(res)}"
            )


# ---- figure 4: the UVDAR data of experiments/tune_filters.py ---------------------------------


def load_tune_filters() -> ModuleType:
    """Import ``experiments/tune_filters.py`` as a module (as the tests do)."""
    spec = importlib.util.spec_from_file_location("tune_filters", TUNE_FILTERS)
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot load {TUNE_FILTERS}")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["tune_filters"] = mod
    spec.loader.exec_module(mod)
    return mod


def figure_4(quick: bool) -> None:
    """Yaw-rate sigma 0.02 rad/s: defaults -> NEES mode (--quick and full), other objectives."""
    mod = load_tune_filters()
    for q in [True] if quick else [True, False]:
        t0 = time.perf_counter()
        st = mod.uvdar_study(quick=q, yaw_rate_sigma=0.02)
        base = st.evaluate(st.defaults)
        tuned = st.evaluate(st.tune().params)
        print(
            f"4. UVDAR, yaw-rate sigma 0.02, {'--quick' if q else 'full'} "
            f"({st.train[0].n_runs} / {st.test[0].n_runs} runs): held-out NEES inside, "
            f"defaults -> NEES mode {pct(base.nees_fraction_inside)} -> "
            f"{pct(tuned.nees_fraction_inside)}; mean NEES {base.nees_mean:.2f} -> "
            f"{tuned.nees_mean:.2f} [{time.perf_counter() - t0:.0f} s; {st.sensor}]"
        )
    name = "--quick data" if quick else "full data"
    others: list[tuple[str, dict[str, Any]]] = [
        ("Cauchy loss per run (loss_scale 2, the default)", {"loss": "cauchy"}),
        ("Cauchy loss per run (loss_scale 1)", {"loss": "cauchy", "loss_scale": 1.0}),
        ("log-ratio residuals", {"statistic": "log_ratio"}),
        ('r_model="diagonal"', {"r_model": "diagonal"}),
    ]
    for label, change in others:
        t0 = time.perf_counter()
        s = st.evaluate(st.tune(**change).params, change.get("r_model", "scaled"))
        print(
            f"4. UVDAR, yaw-rate sigma 0.02, {name}, NEES mode, {label}: held-out NEES inside "
            f"{pct(s.nees_fraction_inside)}, mean NEES {s.nees_mean:.2f} (defaults "
            f"{pct(base.nees_fraction_inside)}) [{time.perf_counter() - t0:.0f} s]"
        )


# ---- command line ---------------------------------------------------------------------------


def parse_only(values: list[str] | None) -> list[int]:
    """The figures asked for by ``--only`` (repeatable, comma lists), all when not given."""
    if not values:
        return [1, 2, 3, 4]
    out: set[int] = set()
    for v in values:
        for part in v.split(","):
            if part.strip() not in ("1", "2", "3", "4"):
                raise argparse.ArgumentTypeError(f"--only: figures are 1, 2, 3, 4, got {part!r}")
            out.add(int(part))
    return sorted(out)


def main(argv: list[str] | None = None) -> int:
    """Run the figures asked for, timing each."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", action="append", metavar="N[,N]", help="figures 1-4 (repeatable)")
    ap.add_argument("--quick", action="store_true", help="figure 4 on the --quick data set only")
    args = ap.parse_args(argv)
    try:
        figures = parse_only(args.only)
    except argparse.ArgumentTypeError as exc:
        ap.error(str(exc))
    runners: dict[int, Callable[[], None]] = {
        1: figure_1,
        2: figure_2,
        3: figure_3,
        4: lambda: figure_4(args.quick),
    }
    for n in figures:
        t0 = time.perf_counter()
        runners[n]()
        print(f"   (figure {n}: {time.perf_counter() - t0:.1f} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
