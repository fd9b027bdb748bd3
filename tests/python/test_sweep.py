"""Parameter sweeps: the grid and seeds expand as documented, bad grids fail before any
run, and the serial, process-pool and Dask backends give the same table."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from swarmfly import sweep

SCENARIO = "paper-static-goal"
SHORT = {"duration": 4.0}  # 40 control periods: enough for every metric to be defined


def short_grid(**extra):
    return {"duration": [SHORT["duration"]], **extra}


def test_expand_grid_and_parse_seeds():
    pts = sweep.expand_grid({"a": [1, 2], "b": ["x", "y", "z"]})
    assert pts == [{"a": a, "b": b} for a in (1, 2) for b in ("x", "y", "z")]
    assert sweep.expand_grid(None) == [{}]
    assert sweep.parse_seeds(3) == [0, 1, 2]
    assert sweep.parse_seeds("0-2,7") == [0, 1, 2, 7]
    assert sweep.parse_seeds(range(4, 6)) == [4, 5]


@pytest.mark.parametrize(
    "kwargs,exc,field",
    [
        (dict(grid={"comm.bogus": [1]}), KeyError, "comm.bogus"),
        (dict(grid={"uvdar.rate_hz": [-1.0]}), ValueError, "uvdar.rate_hz"),
        (dict(grid={"comm.enabled": []}), ValueError, "comm.enabled"),
        (dict(grid={"comm.enabled": "yes"}), ValueError, "comm.enabled"),
        (dict(grid={"": [1, 2]}), ValueError, "^grid: keys must be non-empty"),
        (dict(seeds="3-1"), ValueError, "seeds"),
        (dict(seeds=0), ValueError, "seeds"),
        (dict(seeds=[-1]), ValueError, "seeds"),
        (dict(backend="gpu"), ValueError, "backend"),
        (dict(workers=0), ValueError, "workers"),
        (dict(workers=sweep.MAX_WORKERS + 1), ValueError, "workers"),
        # 10^8 points: refused before one is built (the task list would exhaust the memory)
        (dict(grid={k: list(range(1, 101)) for k in "abcd"}), ValueError, "^grid: .*10000000"),
        (
            dict(grid=short_grid(**{"comm.enabled": [True, False]}), seeds=sweep.MAX_TASKS),
            ValueError,
            "^seeds: 2 grid points x 100000 seeds",
        ),
    ],
)
def test_bad_sweeps_raise_before_running(kwargs, exc, field):
    with pytest.raises(exc, match=field):
        sweep.run_sweep(SCENARIO, **({"grid": short_grid(), "progress": False} | kwargs))


def test_serial_sweep_rows_follow_grid_and_seeds(tmp_path):
    out = tmp_path / "sweep.csv"
    df = sweep.run_sweep(
        SCENARIO, short_grid(**{"comm.enabled": [True, False]}), seeds=2, progress=False, out=out
    )
    assert list(df["comm.enabled"]) == [True, True, False, False]
    assert list(df["seed"]) == [0, 1, 0, 1]
    assert {"d_n", "sigma_d", "cvr_mean", "collisions"} <= set(df.columns)
    assert df["seed"].nunique() == 2 and np.isfinite(df["d_n"]).all()
    # different seeds differ, the saved table is the returned one
    assert df.loc[0, "d_n"] != df.loc[1, "d_n"]
    pd.testing.assert_frame_equal(pd.read_csv(out), df, check_dtype=False)


def test_backends_agree_bit_for_bit():
    grid = short_grid(**{"formation.spacing": [12.0, 14.0]})
    serial = sweep.run_sweep(SCENARIO, grid, seeds=[3], progress=False)
    procs = sweep.run_sweep(
        SCENARIO, grid, seeds=[3], backend="processes", workers=2, progress=False
    )
    dask = sweep.run_sweep(SCENARIO, grid, seeds=[3], backend="dask", workers=2, progress=False)
    pd.testing.assert_frame_equal(serial, procs)
    pd.testing.assert_frame_equal(serial, dask)


def test_dask_backend_starts_beside_another_cluster_on_the_default_port():
    # Two test runs (or two sweeps) on one machine: the first holds 8787, dask's default
    # HTTP port. The sweep's own cluster takes a free port instead, without the "Port 8787
    # is already in use" warning (an error here: pytest runs with -W error).
    import socket

    with socket.socket() as other:
        try:
            other.bind(("127.0.0.1", 8787))
        except OSError:
            pytest.skip("port 8787 is taken on this machine already")
        other.listen()
        df = sweep.run_sweep(SCENARIO, short_grid(), seeds=[0], backend="dask", workers=1)
    assert len(df) == len(sweep.expand_grid(short_grid()))


def test_cli_sweep_prints_grouped_table_and_writes_csv(tmp_path, capsys):
    from swarmfly.cli import main

    out = tmp_path / "s.csv"
    rc = main(
        [
            "sweep",
            SCENARIO,
            "--grid",
            "duration=[4.0]",
            "--grid",
            "comm.enabled=[true,false]",
            "--seeds",
            "0-1",
            "--backend",
            "serial",
            "--quiet",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "d_n" in text and "True" in text and "False" in text
    assert len(pd.read_csv(out)) == 4


def test_cli_sweep_set_applies_to_every_point_and_is_the_same_as_a_one_value_grid(tmp_path):
    from swarmfly.cli import main

    common = [SCENARIO, "--grid", "comm.enabled=[true,false]", "--seeds", "0"]
    common += ["--backend", "serial", "--quiet", "--out"]
    by_set, by_grid = tmp_path / "set.csv", tmp_path / "grid.csv"
    assert (
        main(["sweep", *common, str(by_set), "--set", "duration=3.0", "--set", "n_worlds=2"]) == 0
    )
    one = ["--grid", "duration=[3.0]", "--grid", "n_worlds=[2]"]
    assert main(["sweep", *common, str(by_grid), *one]) == 0
    a, b = pd.read_csv(by_set), pd.read_csv(by_grid)
    assert len(a) == 4  # 2 points x 1 seed x 2 worlds: n_worlds=2 reached every point
    metrics = ["d_n", "sigma_d", "cvr_mean", "min_distance"]
    np.testing.assert_array_equal(a[metrics].to_numpy(), b[metrics].to_numpy())


def test_a_parquet_out_path_writes_parquet(tmp_path, monkeypatch):
    # It had written CSV text into x.parquet; the same table must come back from Parquet.
    import swarmfly.sim as sim

    grid = {"comm.enabled": [True, False]}
    cfg = sim.load_config(SCENARIO, {"duration": 2.0})
    t = sweep.run_sweep(cfg, grid, seeds=1, progress=False, out=tmp_path / "x.parquet")
    back = pd.read_parquet(tmp_path / "x.parquet")
    pd.testing.assert_frame_equal(back, t)
    # without pyarrow: refused before any run, naming the way out
    import builtins

    real = builtins.__import__

    def no_pyarrow(name, *a, **k):
        if name == "pyarrow":
            raise ImportError(name)
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_pyarrow)
    calls = []
    y = tmp_path / "y.parquet"
    with pytest.raises(ValueError, match=r"^out: writing .*y\.parquet needs pyarrow"):
        sweep.run_sweep(cfg, grid, seeds=1, progress=False, out=y, task_fn=calls.append)
    assert calls == [] and not (tmp_path / "y.parquet").exists()


def test_cli_sweep_refuses_a_key_both_set_and_swept(capsys):
    from swarmfly.cli import main

    args = ["sweep", SCENARIO, "--grid", "comm.enabled=[true,false]", "--set", "comm.enabled=true"]
    assert main([*args, "--quiet"]) == 2
    assert "--set: comm.enabled is swept by --grid too" in capsys.readouterr().err
    assert main(["sweep", SCENARIO, "--set", "uvdar.nope=1", "--quiet"]) == 2
    assert "uvdar.nope: unknown key" in capsys.readouterr().err


def test_cli_sweep_rejects_a_non_array_grid(capsys):
    from swarmfly.cli import main

    assert main(["sweep", SCENARIO, "--grid", "comm.enabled=true", "--quiet"]) == 2
    # in TOML, with an example of the key's own kind (it had said "=[1, 2], got True")
    err = capsys.readouterr().err
    assert "comm.enabled=[true, false], got true" in err, err
    assert main(["sweep", SCENARIO, "--grid", "stack.flocking.d_des=13.0", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "stack.flocking.d_des=[13.0, ...], got 13.0" in err, err


@pytest.mark.parametrize(
    ("command", "option", "item"), [("sweep", "--grid", "=[1,2]"), ("run", "--set", " =3")]
)
def test_cli_names_the_option_of_an_empty_key(capsys, command, option, item):
    from swarmfly.cli import main

    assert main([command, SCENARIO, option, item, "--quiet"]) == 2
    assert f"swarmfly: error: {option}: expected KEY=VALUE with a non-empty KEY" in (
        capsys.readouterr().err
    )
