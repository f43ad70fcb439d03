"""The package's structure: imports point down the layer order of pyproject.toml's import-linter contract (the
README's "Layout"), no private name crosses a module, and only skinrender.render imports mitsuba or drjit."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "skinrender"


def _modules():
    for path in sorted(PKG.rglob("*.py")):
        yield path, ast.parse(path.read_text(), filename=str(path))


def test_imports_point_down_the_layers():
    exe = Path(sys.executable).with_name("lint-imports")
    r = subprocess.run([str(exe), "--no-cache"], capture_output=True, text=True, cwd=PKG.parent)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert "1 kept, 0 broken" in r.stdout


def test_no_private_name_crosses_a_module():
    crossings = []
    for path, tree in _modules():
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("skinrender"):
                crossings += [f"{path.relative_to(PKG.parent)}: {node.module}.{a.name}" for a in node.names
                              if a.name.startswith("_") and not a.name.startswith("__")]
    assert not crossings, "private names imported across modules:\n" + "\n".join(crossings)


def test_only_render_imports_mitsuba_and_drjit():
    outside = []
    for path, tree in _modules():
        rel = path.relative_to(PKG)
        for node in ast.walk(tree):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            if any(n.split(".")[0] in ("mitsuba", "drjit") for n in names) and rel.parts[0] != "render":
                outside.append(str(rel))
    assert not outside, f"mitsuba/drjit imported outside skinrender/render: {sorted(set(outside))}"
