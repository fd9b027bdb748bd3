"""The ``swarmfly`` command line and the sweep's argument checks: every bad argument is
refused before any simulation runs, with a one-line ``swarmfly: error: <option>: ...``
naming the option and a non-zero exit, never a traceback."""

from __future__ import annotations

import ast
import doctest
import importlib
import importlib.metadata
import importlib.util
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

import swarmfly.sim as sim
from swarmfly import cli, sweep

PRESET = "paper-static-goal"
FAST = ["--set", "duration=0.3", "--set", "mode='perfect'", "--quiet"]
UNWRITABLE = Path("/proc/nope")  # mkdir fails (ENOENT) even for root
needs_proc = pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs Linux /proc")


def _refused(argv: list[str], capsys: pytest.CaptureFixture[str], option: str) -> str:
    """Run the CLI, check it fails on one line naming ``option`` and printed no result."""
    rc = cli.main(argv)
    captured = capsys.readouterr()
    assert rc != 0
    assert captured.err.startswith(f"swarmfly: error: {option}: "), captured.err
    assert captured.err.count("\n") == 1 and "Traceback" not in captured.err
    assert "seed 0:" not in captured.out  # nothing ran
    return captured.err


def _never_run(task: sweep.SweepTask) -> list[dict]:
    raise AssertionError(f"task {task} ran although the sweep's arguments were bad")


# ------------------------------------------------------------ 1. unwritable --out
@needs_proc
def test_unwritable_out_is_refused_before_any_run(capsys):
    _refused(["run", PRESET, *FAST, "--out", str(UNWRITABLE)], capsys, "--out")
    grid = ["sweep", PRESET, "--grid", "duration=[0.3]", "--seeds", "0", "--backend", "serial"]
    _refused([*grid, "--quiet", "--out", str(UNWRITABLE / "x.csv")], capsys, "--out")
    with pytest.raises(ValueError, match=r"^out: cannot write"):
        sweep.run_sweep(
            PRESET,
            {"duration": [0.3]},
            seeds=[0],
            progress=False,
            task_fn=_never_run,
            out=UNWRITABLE / "x.csv",
        )


def test_an_empty_out_is_refused_not_taken_for_no_output(capsys):
    # `if args.out:` had read --out '' as "no --out": the runs went unsaved in silence
    assert "must not be empty" in _refused(["run", PRESET, *FAST, "--out", ""], capsys, "--out")
    grid = ["sweep", PRESET, "--grid", "duration=[0.3]", "--seeds", "0", "--backend", "serial"]
    assert "must not be empty" in _refused([*grid, "--quiet", "--out", " "], capsys, "--out")


def test_out_directory_is_created_before_the_run(tmp_path):
    d = tmp_path / "a" / "b"
    assert sweep.check_out_path("--out", d, directory=True) == d and d.is_dir()
    f = tmp_path / "c" / "t.csv"
    sweep.check_out_path("--out", f, directory=False)
    assert f.parent.is_dir() and not f.exists()  # checked, not left behind


# ------------------------------------------------------------ 2. repeated grid values
def test_a_grid_value_given_twice_is_refused(capsys):
    # The same value twice is the same runs twice: they would count double in the means.
    err = _refused(
        [
            "sweep",
            PRESET,
            "--grid",
            "comm.enabled=[true,true]",
            "--seeds",
            "0-1",
            "--backend",
            "serial",
            "--quiet",
        ],
        capsys,
        "--grid",
    )
    assert "comm.enabled: value True given twice" in err
    with pytest.raises(ValueError, match=r"^grid\['formation.spacing'\]: value 13.0 given twice"):
        sweep.run_sweep(
            PRESET,
            {"formation.spacing": [11.0, 13.0, 13.0]},
            seeds=[0],
            progress=False,
            task_fn=_never_run,
        )
    with pytest.raises(ValueError, match=r"^grid\['goal.position'\]: value \[1.0, 2.0\] given"):
        sweep.expand_grid({"goal.position": [[1.0, 2.0], [3.0, 4.0], [1.0, 2.0]]})
    assert len(sweep.expand_grid({"a": [1, 2], "b": [[1.0, 2.0], [2.0, 1.0]]})) == 4


# ------------------------------------------------------------ 3. log.enabled = false
def test_a_run_without_log_is_refused_before_flying(tmp_path, capsys):
    # run and sweep print the log's metrics: without the log they used to fly the whole
    # flight, then fail with "no metrics".
    off = ["--set", "log.enabled=false"]
    err = _refused(
        ["run", PRESET, *FAST, *off, "--out", str(tmp_path / "r")], capsys, "log.enabled"
    )
    assert "sim.Simulation" in err and not any((tmp_path / "r").glob("*"))
    grid = ["sweep", PRESET, "--grid", "duration=[0.3]", "--seeds", "0", "--backend", "serial"]
    err = _refused([*grid, "--quiet", "--grid", "log.enabled=[true,false]"], capsys, "log.enabled")
    assert "sim.Simulation" in err
    with pytest.raises(ValueError, match=r"^log.enabled: a sweep needs the log"):
        sweep.run_sweep(
            PRESET, {"log.enabled": [False]}, seeds=[0], progress=False, task_fn=sweep.run_task
        )


# ------------------------------------------------------------ 4. --seeds / parse_seeds
def test_seed_specs_are_bounded_and_negative_seeds_say_so(capsys):
    # 0-1000000000 (a typo for 0-10) used to build a billion-element list and be OOM-killed:
    # it is refused from the spec alone, before any list is built.
    huge = "0-1000000000000000000"  # 1e18 seeds: a list of them could never be built
    with pytest.raises(ValueError, match=rf"^--seeds: .* more than the limit of {cli.MAX_SEEDS}"):
        cli.parse_seeds(huge)
    with pytest.raises(ValueError, match=r"^--seeds: .*limit"):
        cli.parse_seeds(f"0-{cli.MAX_SEEDS - 1},{cli.MAX_SEEDS}")  # one over, across parts
    assert len(cli.parse_seeds(f"1-{cli.MAX_SEEDS}")) == cli.MAX_SEEDS  # the limit itself is fine
    for spec in ("-1", "0,-3", "-2-4"):
        with pytest.raises(ValueError, match=r"^--seeds: seeds must be >= 0"):
            cli.parse_seeds(spec)
    assert ">= 0" in _refused(["run", PRESET, *FAST, "--seeds", "-1"], capsys, "--seeds")
    # the Python API names its own argument, not the CLI option
    for bad, what in (("1,1", "given twice"), ("4-1", "expected"), (huge, "limit"), ("-1", ">= 0")):
        with pytest.raises(ValueError, match=rf"^seeds: .*{what}"):
            sweep.parse_seeds(bad)
    for bad in (cli.MAX_SEEDS + 1, range(cli.MAX_SEEDS + 1)):
        with pytest.raises(ValueError, match=r"^seeds: .*at most"):
            sweep.parse_seeds(bad)


# ------------------------------------------------------------ 5. closed output pipe
@pytest.mark.parametrize(
    "argv",
    [["presets"], ["run", PRESET, *FAST]],
    ids=["presets", "run"],
)
def test_a_closed_output_pipe_ends_quietly(argv):
    # `swarmfly presets | head -1`: the reader goes away; here it is gone before the
    # first write, so the outcome does not depend on timing.
    r, w = os.pipe()
    os.close(r)
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "swarmfly", *argv], stdout=w, stderr=subprocess.PIPE, check=False
        )
    finally:
        os.close(w)
    assert proc.returncode == 141, proc.stderr
    assert b"Traceback" not in proc.stderr and b"BrokenPipeError" not in proc.stderr


# ------------------------------------------------------------ 6. help and --version
def _help(argv: list[str], capsys: pytest.CaptureFixture[str], main=cli.main) -> str:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 0
    return capsys.readouterr().out


def _words(text: str) -> str:
    return " ".join(text.split())


def test_help_describes_the_command_with_examples_and_version(capsys):
    text = _help(["--help"], capsys)
    first = cli.__doc__.split("\n\n")[0]
    assert _words(first) in _words(text) and "``" not in text  # a description, not raw RST
    assert "--version" in text and "examples:" in text
    # every example of the module docstring, line for line (continuations kept)
    examples = cli.__doc__.split("::\n", 1)[1].strip().splitlines()
    assert len(examples) >= 5 and all(line.strip() in text for line in examples)
    assert text.rstrip().endswith(examples[-1].strip())
    assert (
        _help(["--version"], capsys).strip() == f"swarmfly {importlib.metadata.version('swarmfly')}"
    )
    show = _help(["show", "--help"], capsys)
    assert "--set KEY=VALUE  override a dotted key" in show


def test_flagship_help_shows_its_whole_first_paragraph(capsys):
    path = Path(__file__).parents[2] / "experiments" / "flagship.py"
    spec = importlib.util.spec_from_file_location("flagship_cli", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    text = _words(_help(["--help"], capsys, mod.main))
    first = _words(mod.__doc__.split("\n\n")[0].replace("``", ""))
    assert first.endswith("(and Table I for CVR and lambda).") and first in text


# ------------------------------------------------------------ 7. doctest examples
@pytest.mark.parametrize("name", ["swarmfly.sim", "swarmfly.sweep", "swarmfly.sim.runner"])
def test_docstring_examples_pass_under_doctest(name):
    # The examples that fly a swarm are skipped; the others run (they used to fail with
    # NameError: only their import line was skipped).
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS, verbose=False)
    assert result.failed == 0 and result.attempted > 0


# ------------------------------------------------------------ 8. the documented sweep
def _documented_sweeps() -> dict[str, dict[str, list]]:
    """The grid of the sweep example in README.md, the CLI's help and swarmfly.sweep."""
    readme = (Path(__file__).parents[2] / "README.md").read_text(encoding="utf-8")

    def shell_grid(text: str) -> dict[str, list]:
        found = re.findall(r'--grid "([\w.]+)=(\[[^\]]*\])"', text)
        return {k: tomllib.loads(f"v = {v}")["v"] for k, v in found}

    (line,) = [ln for ln in sweep.__doc__.splitlines() if ln.startswith(">>> grid = ")]
    return {
        "README.md": shell_grid(readme),
        "swarmfly.cli": shell_grid(cli.__doc__),
        "swarmfly.sweep": ast.literal_eval(line.removeprefix(">>> grid = ")),
    }


@pytest.mark.parametrize("where", ["README.md", "swarmfly.cli", "swarmfly.sweep"])
def test_documented_sweep_varies_the_desired_distance(where):
    # The example sweeps the spacing the swarm keeps: the flocking law's d_des (eq:control).
    # formation.spacing, which it used to show, only moves the initial lattice.
    from swarmfly.sim.runner import stack_params
    from swarmfly.stack import StackParams

    grid = _documented_sweeps()[where]
    assert grid.pop("comm.enabled") == [True, False]
    ((key, values),) = grid.items()
    assert len(values) >= 3
    for v in values:
        cfg = sim.load_config(PRESET, {key: v})
        assert stack_params(StackParams, cfg.stack).flocking.d_des == v, key


# ------------------------------------------------------------ 9. what a sweep's files say
def test_a_sweep_over_array_values_summarises_and_writes_a_rerunnable_scenario(tmp_path, capsys):
    # A list grid value had ended the CLI in a traceback at its summary (pandas cannot group
    # by a list), after every run; the table alone had not said what was run.
    out = tmp_path / "gp.csv"
    argv = ["sweep", PRESET, "--set", "duration=0.5", "--seeds", "3", "--backend", "serial"]
    argv += ["--grid", "goal.position=[[100.0,0.0],[150.0,20.0]]", "--quiet", "--out", str(out)]
    assert cli.main(argv) == 0
    printed = capsys.readouterr().out
    rows = [line.split("  ")[0].strip() for line in printed.splitlines()[3:5]]
    assert rows == ["[100.0, 0.0]", "[150.0, 20.0]"]  # the grid's own order, as TOML
    import pandas as pd

    table = pd.read_csv(out)
    side = sweep.config_path(out)
    assert side == tmp_path / "gp.toml" and str(side) in printed
    header = [ln for ln in side.read_text().splitlines() if ln.startswith("#")]
    assert "goal.position" in header[1] and "[3]" in header[1]
    # The scenario beside the table: the --set applied, the grid key at its base value, and
    # with the row's override and seed it flies that row again.
    base = sim.load_config(side)
    assert base.duration == 0.5 and list(base.goal.position) == [200.0, 0.0]
    again = sim.load_config(side, {"goal.position": [150.0, 20.0]})
    m = sim.Simulation(again, seed=3).run().metrics()
    assert table["seed"].tolist() == [3, 3]
    assert m["d_n"][0] == table["d_n"][1] and m["cvr_mean"][0] == table["cvr_mean"][1]


def test_a_sweep_csv_writes_array_and_table_values_as_the_toml_grid_takes_them(tmp_path):
    # The cells had been Python's repr ({'d_des': 11.0}), which --grid and --set refuse; each
    # is now the TOML text that gives the row's value back.
    import tomllib

    import pandas as pd

    out = tmp_path / "t.csv"
    argv = ["sweep", PRESET, "--set", "duration=0.3", "--seeds", "0", "--backend", "serial"]
    argv += ["--grid", "stack.flocking=[{d_des=11.0},{d_des=13.5, kp=0.5}]"]
    argv += ["--grid", "goal.position=[[100.0,0.0]]", "--quiet", "--out", str(out)]
    assert cli.main(argv) == 0
    table = pd.read_csv(out)
    assert table["stack.flocking"].tolist() == ["{d_des = 11.0}", "{d_des = 13.5, kp = 0.5}"]
    for cell, want in zip(table["stack.flocking"], [{"d_des": 11.0}, {"d_des": 13.5, "kp": 0.5}]):
        assert tomllib.loads(f"v = {cell}")["v"] == want
        assert cli._parse_set([f"stack.flocking={cell}"]) == {"stack.flocking": want}
    assert tomllib.loads(f"v = {table['goal.position'][0]}")["v"] == [100.0, 0.0]


def test_a_sweep_table_is_csv_or_parquet_by_name(tmp_path, capsys):
    # x.xlsx had been written as CSV text under an Excel name.
    grid = ["sweep", PRESET, "--grid", "duration=[0.3]", "--seeds", "0", "--backend", "serial"]
    for bad in ("x.xlsx", "table", "t.toml"):
        err = _refused([*grid, "--quiet", "--out", str(tmp_path / bad)], capsys, "--out")
        assert "give a .csv or .parquet path" in err
        with pytest.raises(ValueError, match=r"^out: .*give a \.csv or \.parquet path"):
            sweep.run_sweep(
                PRESET, {"duration": [0.3]}, 1, progress=False, task_fn=_never_run, out=bad
            )
    assert list(tmp_path.iterdir()) == []


def test_a_seed_set_where_seeds_decide_is_refused(capsys):
    # --set seed=5 had been ignored in silence: the runs took --seeds (or the sweep's 0-3).
    err = _refused(["run", PRESET, *FAST, "--set", "seed=5", "--seeds", "0"], capsys, "--set")
    assert "--seeds" in err
    grid = ["sweep", PRESET, "--grid", "duration=[0.3]", "--backend", "serial", "--quiet"]
    _refused([*grid, "--set", "seed=5"], capsys, "--set")
    # Without --seeds, run flies the scenario's own seed, the one --set gives.
    assert cli.main(["run", PRESET, *FAST, "--set", "seed=5"]) == 0
    assert capsys.readouterr().out.startswith("seed 5:")


def test_a_run_it_could_not_score_is_refused_before_flying(capsys, monkeypatch):
    # v_D = 0 (documented >= 0) flew the whole run, then failed at the metrics, saving nothing.
    def flew(*args, **kwargs):
        raise AssertionError("the run flew")

    monkeypatch.setattr(sim.Simulation, "run", flew)
    err = _refused(["run", PRESET, *FAST, "--set", "control.v_D=0.0"], capsys, "metrics.v_desired")
    assert "control.v_D" in err
    grid = ["sweep", PRESET, *FAST, "--grid", "n_agents=[3]", "--seeds", "0"]
    _refused(
        [*grid, "--backend", "serial", "--set", "control.v_D=0.0"], capsys, "metrics.v_desired"
    )


def test_a_sweep_never_writes_over_the_scenario_it_sweeps(tmp_path, capsys):
    # my.toml with --out my.csv had replaced the user's file (comments lost, --set baked in).
    mine = tmp_path / "my.toml"
    mine.write_text(sim.load_config(PRESET, {"mode": "perfect"}).to_toml() + "# mine\n")
    before = mine.read_text()
    argv = ["sweep", str(mine), "--grid", "duration=[0.3]", "--seeds", "0", "--backend", "serial"]
    err = _refused([*argv, "--quiet", "--out", str(tmp_path / "my.csv")], capsys, "--out")
    assert "scenario file being swept" in err
    with pytest.raises(ValueError, match=r"^out: the sweep writes its scenario beside"):
        sweep.run_sweep(mine, {"duration": [0.3]}, 1, progress=False, out=tmp_path / "my.csv")
    assert mine.read_text() == before and not (tmp_path / "my.csv").exists()
