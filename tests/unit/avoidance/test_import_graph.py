"""avoidance/ must import nothing from hil/, vehicle/ or depthtrain/ (checked on the AST)."""

from __future__ import annotations

import ast
from pathlib import Path

import avoidance

FORBIDDEN = ("hil", "vehicle", "depthtrain")
ROOT = Path(avoidance.__file__).resolve().parent


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.append(node.module)
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) in (
            "import_module",
            "__import__",
        ):
            names += [a.value for a in node.args if isinstance(a, ast.Constant) and isinstance(a.value, str)]
    return names


def test_every_module_is_scanned() -> None:
    files = list(ROOT.rglob("*.py"))
    assert len(files) >= 15
    assert ROOT / "pipeline.py" in files


def test_avoidance_imports_nothing_from_the_harness() -> None:
    bad = []
    for path in sorted(ROOT.rglob("*.py")):
        for name in _imports(path):
            if name.split(".")[0] in FORBIDDEN:
                bad.append(f"{path.relative_to(ROOT.parent)}: {name}")
    assert bad == []


def test_checker_catches_a_forbidden_import(tmp_path: Path) -> None:
    f = tmp_path / "m.py"
    f.write_text("import os\nfrom vehicle.sim import Simulation\nimport importlib\nimportlib.import_module('hil.cli')\n")
    assert [n for n in _imports(f) if n.split(".")[0] in FORBIDDEN] == ["vehicle.sim", "hil.cli"]
