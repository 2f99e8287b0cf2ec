"""The layers of docs/architecture.md hold: `lint-imports` keeps pyproject's contracts, and
would catch an import that points back up."""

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
    assert "Contracts: 2 kept, 0 broken." in proc.stdout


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
