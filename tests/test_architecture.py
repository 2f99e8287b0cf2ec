"""The layers of docs/architecture.md hold: `lint-imports` keeps pyproject's contracts, and
would catch an import that points back up; no module imports itself round a cycle, not
even for a type annotation."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

from ilfas_cosim.paths import project_root

LINT = Path(sys.executable).with_name("lint-imports")


def lint(root: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(root)}
    return subprocess.run([str(LINT), "--no-cache", "--config", str(root / "pyproject.toml")],
                          cwd=root, env=env, capture_output=True, text=True, timeout=120)


def test_the_layer_contracts_are_kept():
    proc = lint(project_root())
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    assert "Contracts: 3 kept, 0 broken." in proc.stdout


def test_a_back_pointing_import_breaks_the_layers(tmp_path):
    root = project_root()
    shutil.copytree(root / "ilfas_cosim", tmp_path / "ilfas_cosim",
                    ignore=shutil.ignore_patterns("__pycache__", "*.so", "*.fmu"))
    shutil.copy(root / "pyproject.toml", tmp_path / "pyproject.toml")
    model = tmp_path / "ilfas_cosim" / "cases" / "model.py"  # cases sits below envs
    model.write_text(model.read_text() + "\nfrom ..envs import harbour  # noqa\n")
    proc = lint(tmp_path)
    assert proc.returncode != 0
    assert "ilfas_cosim.cases is not allowed to import ilfas_cosim.envs" in proc.stdout
    assert "ilfas_cosim.cases.model -> ilfas_cosim.envs.harbour" in proc.stdout


def _cycles(graph) -> list[list[str]]:
    """The module graph's strongly connected components of more than one module."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's algorithm
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph.find_modules_directly_imported_by(v):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            part = []
            while True:
                w = stack.pop()
                part.append(w)
                if w == v:
                    break
            if len(part) > 1:
                found.append(sorted(part))

    for m in sorted(graph.modules):
        if m not in index:
            visit(m)
    return found


def test_no_module_imports_round_a_cycle_type_checking_imports_included():
    import grimp

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 5000))
    graph = grimp.build_graph("ilfas_cosim", exclude_type_checking_imports=False)
    assert _cycles(graph) == []
    # and the check sees one: an annotation's import that points back makes a cycle
    graph.add_import(importer="ilfas_cosim.cosim.execution", imported="ilfas_cosim.cosim.roles")
    assert _cycles(graph) == [["ilfas_cosim.cosim.execution", "ilfas_cosim.cosim.roles"]]
