"""Package-level properties: committed stubs match the module; the public API is documented."""

from __future__ import annotations

import inspect
import itertools
import subprocess
import sys
from pathlib import Path

import swarmfly

ROOT = Path(__file__).resolve().parents[2]


def test_committed_stubs_match_the_built_module():
    r = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "gen_stubs.py"), "--check"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stdout + r.stderr


def test_every_core_signature_names_its_python_types():
    # A function bound before the class it takes had the C++ name in its signature (help()
    # showed `vasarhelyi_rollout(params: swarmfly::VasarhelyiParams, ...)`, the stub
    # `params: ...`): pybind11 names a type it does not know yet by its C++ name.
    from swarmfly import _core

    cxx = []
    for name, obj in vars(_core).items():
        docs = [getattr(obj, "__doc__", None)]
        if isinstance(obj, type):
            docs += [getattr(m, "__doc__", None) for m in vars(obj).values()]
        for doc in filter(None, docs):
            sigs = [ln for ln in doc.splitlines() if ln.split("(")[0].strip().isidentifier()]
            cxx += [f"{name}: {ln[:100]}" for ln in sigs if "(" in ln and "::" in ln]
    assert not cxx, cxx
    stub = (ROOT / "swarmfly" / "_core.pyi").read_text()
    assert ": ...," not in stub and ": ...)" not in stub


def test_every_public_name_and_method_has_a_docstring():
    missing = []
    for name in swarmfly.__all__:
        obj = getattr(swarmfly, name)
        if not (inspect.getdoc(obj) or "").strip():
            missing.append(name)
        if inspect.isclass(obj):
            for attr, member in vars(obj).items():
                if attr.startswith("_") or not (
                    inspect.isfunction(member) or isinstance(member, property)
                ):
                    continue
                if not (inspect.getdoc(member) or "").strip():
                    missing.append(f"{name}.{attr}")
    assert not missing, f"undocumented public names: {missing}"


def test_py_typed_marker_is_shipped():
    assert (Path(swarmfly.__file__).parent / "py.typed").exists()


def test_model_doc_is_assembled_from_its_sections():
    r = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "build_model_doc.py"), "--check"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stdout


def test_readme_quickstart_runs_and_estimates_the_velocity(capsys):
    text = (ROOT / "README.md").read_text()
    code = text.split("## Quickstart", 1)[1].split("```python", 1)[1].split("```", 1)[0]
    exec(compile(code, "README.md", "exec"), {})
    printed = capsys.readouterr().out.replace("[", " ").replace("]", " ").split()
    vx, vy, sx, sy = (float(v) for v in printed)
    assert abs(vx - 5.0) < 3 * sx and abs(vy) < 3 * sy
    assert max(sx, sy) < 1.0


def _has_section(doc: str, *names: str) -> bool:
    lines = doc.splitlines()
    return any(
        a.strip() in names and b.strip() and set(b.strip()) == {"-"}
        for a, b in itertools.pairwise(lines)
    )


def test_every_public_function_and_class_has_a_numpydoc_parameters_or_attributes_section():
    # Functions document their Parameters; classes their constructor Parameters or, for
    # records (dataclasses, NamedTuples, enums), their Attributes. A one-line docstring
    # says what a name is, not what it takes or holds (the audit of the numpydoc sections).
    missing = []
    for name in swarmfly.__all__:
        obj = getattr(swarmfly, name)
        doc = inspect.getdoc(obj) or ""
        if inspect.isfunction(obj):
            if not _has_section(doc, "Parameters"):
                missing.append(name)
        elif inspect.isclass(obj) and not _has_section(doc, "Parameters", "Attributes"):
            missing.append(name)
    assert not missing, f"public names without a Parameters/Attributes section: {missing}"


def test_the_doctest_examples_of_the_documented_modules_pass():
    import doctest

    from swarmfly import control, filters, mrse, tuning

    for module in (control, mrse, tuning, filters):
        result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
        assert result.attempted > 0, f"{module.__name__}: no examples found"
        assert result.failed == 0, f"{module.__name__}: {result.failed} examples failed"


DOCS = ["README.md", "docs/usage.md", "docs/model.md"]


def _tracked_files() -> list[str]:
    out = subprocess.run(
        ["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=False
    ).stdout.split()
    if not out:  # not a git checkout (e.g. an sdist): every file on disk
        out = [str(p.relative_to(ROOT)) for p in ROOT.rglob("*") if p.is_file()]
    return out


def test_docs_name_only_files_and_python_names_that_exist():
    # docs/model.md maps each equation to code: a renamed file or function must not leave
    # it pointing at nothing. Every `path.ext` the docs quote is a project file (or the
    # tail of one's path), and every `swarmfly.x.y` resolves.
    import importlib
    import re

    files = _tracked_files()
    missing, unresolved = [], []
    for doc in DOCS:
        text = (ROOT / doc).read_text(encoding="utf-8")
        for path in set(re.findall(r"`([A-Za-z0-9_./-]+\.(?:py|cpp|hpp|md|toml|ipynb))`", text)):
            if not any(f == path or f.endswith("/" + path) for f in files):
                missing.append(f"{doc}: {path}")
        for name in set(re.findall(r"`(swarmfly(?:\.[A-Za-z_]\w*)+)", text)):
            parts = name.split(".")
            for i in range(len(parts), 0, -1):
                try:
                    obj = importlib.import_module(".".join(parts[:i]))
                except ImportError:
                    continue
                try:
                    for attr in parts[i:]:
                        obj = getattr(obj, attr)
                except AttributeError:
                    unresolved.append(f"{doc}: {name}")
                break
            else:
                unresolved.append(f"{doc}: {name}")
    assert not missing, missing
    assert not unresolved, unresolved
