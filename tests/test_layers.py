"""The house rules of DESIGN.md, read from the source: imports point only down the layers, no import circle, every module says first what it owns, no module is over 800 lines."""

from __future__ import annotations

import ast
import graphlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# DESIGN.md's layers; drivers may read the coach's vocabulary and nothing else of it
LAYERS = {"vehicles": 0, "tracks": 0, "assets": 0, "sim": 1, "drivers": 2, "coach": 2,
          "study": 3}
DRIVERS_MAY_READ = {"coach.instructions"}
MAX_LINES = 800
LONG_ALLOWED = {"sim/kernel.py"}  # the numba kernel: one compiled function's worth of physics


def modules() -> dict[str, Path]:
    out = {}
    for package in LAYERS:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


def imports(path: Path) -> set[str]:
    """The project modules a file imports, at the top or inside functions."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
    known = modules()
    return {name for name in found if name in known}


def allowed(here: str, target: str) -> bool:
    """Whether a module of package ``here`` may import ``target``."""
    there = target.split(".")[0]
    if there in (here, "assets"):  # within a package; the package data anyone may read
        return True
    if LAYERS[there] < LAYERS[here]:
        return True
    return here == "drivers" and target in DRIVERS_MAY_READ


def test_imports_point_only_down_the_layers() -> None:
    wrong = [f"{name} imports {target}" for name, path in modules().items()
             for target in sorted(imports(path)) if not allowed(name.split(".")[0], target)]
    assert not wrong, "\n".join(wrong)


def test_nothing_imports_study() -> None:
    users = [f"{name} imports {t}" for name, path in modules().items()
             if not name.startswith("study") for t in imports(path) if t.startswith("study")]
    assert not users, "\n".join(users)


def test_no_import_circle() -> None:
    graph = {name: imports(path) - {name} for name, path in modules().items()}
    try:
        graphlib.TopologicalSorter(graph).prepare()
    except graphlib.CycleError as exc:
        pytest.fail("import circle: " + " -> ".join(exc.args[1]))


@pytest.mark.parametrize("name", sorted(modules()))
def test_every_module_says_what_it_owns(name: str) -> None:
    path = modules()[name]
    doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8")))
    assert doc and doc.splitlines()[0].strip(), f"{path}: no docstring saying what it owns"


def test_no_module_is_over_800_lines() -> None:
    long = [f"{p.relative_to(ROOT)}: {n} lines" for p in modules().values()
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_LINES
            and str(p.relative_to(ROOT)) not in LONG_ALLOWED]
    assert not long, "\n".join(long)
