"""Every walkthrough in notebooks/ executes top to bottom (its cells hold their own asserts)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parents[2] / "notebooks").glob("*.ipynb"))


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_executes(path, monkeypatch, tmp_path):
    monkeypatch.setenv(
        "JUPYTER_PLATFORM_DIRS", "1"
    )  # silences jupyter_core's path-migration warning
    # the inline backend, as in Jupyter (headless: it renders PNGs, needs no display);
    # "Agg" would leave the executed notebook without its figures
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(path, as_version=4)
    NotebookClient(
        nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    ).execute()
    errors = [
        o
        for c in nb.cells
        if c.cell_type == "code"
        for o in c.get("outputs", [])
        if o.output_type == "error"
    ]
    assert not errors
    # and nothing on stderr: no warning of ours or of a library we call (e.g. tqdm.auto's
    # "IProgress not found" without ipywidgets, which is not a dependency)
    stderr = [
        o.text
        for c in nb.cells
        if c.cell_type == "code"
        for o in c.get("outputs", [])
        if o.output_type == "stream" and o.name == "stderr"
    ]
    assert not stderr, stderr
    # a notebook that plots shows its figures inline (no matplotlib.use("Agg") in it)
    if any("plt." in c.source for c in nb.cells if c.cell_type == "code"):
        images = [
            o
            for c in nb.cells
            if c.cell_type == "code"
            for o in c.get("outputs", [])
            if o.output_type in ("display_data", "execute_result")
            and "image/png" in o.get("data", {})
        ]
        assert images, f"{path.name}: no figure in the executed notebook"
    assert os.environ.get("JUPYTER_PLATFORM_DIRS") == "1"
