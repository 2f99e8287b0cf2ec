"""Where the project's folders are: the checkout the package runs from, or ``$ILFAS_HOME``."""

from __future__ import annotations

import os
from pathlib import Path


def project_root() -> Path:
    """The folder holding ``fmus/``, ``plugins/``, ``cases/`` and ``recordings/``."""
    env = os.environ.get("ILFAS_HOME")
    if env:
        return Path(env).resolve()
    return Path(__file__).resolve().parent.parent


def fmus_dir() -> Path:
    return project_root() / "fmus"


def plugins_dir() -> Path:
    return project_root() / "plugins"
