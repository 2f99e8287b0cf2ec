"""What every room of the command line shares: exit codes, help texts, config loading."""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import CosimError

if TYPE_CHECKING:
    from ..config import Config

EXIT_BAD_INPUT = 2

POLICY_HELP = ("the autonomous ship's Sailing policy: learned (default: the weights shipped in "
               "the package), a Sailing checkpoint (.pt) from 'ilfas-cosim train', or the "
               "scripted fallbacks scripted (traffic-blind), colreg (keeps clear by the "
               "collision regulations) and keep")
CONTROL_HELP = ("the Control layer of every ship: learned (the one shipped in the package, "
                "retrained offline from recordings), or a checkpoint (control.pt from "
                "'ilfas-cosim control train|retrain'); pid or left out: the PID autopilot")
RAY_HELP = ("run the workers on Ray: alone, a local cluster of this machine; with HOST:PORT "
            "(or auto), the cluster started there by `ray start --head` (docs/scaling.md). "
            "The figures are those of the local path")


def add_ray_argument(parser: argparse.ArgumentParser) -> None:
    """``--ray [ADDRESS]``: Ray as the distributed engine (``local`` when no address)."""
    from ..cluster import LOCAL

    parser.add_argument("--ray", nargs="?", const=LOCAL, metavar="ADDRESS", help=RAY_HELP)


def start_ray(args: argparse.Namespace, workers: int, what: str = "--workers") -> None:
    """Join (or start) the cluster now, before any work: a bad address or a missing package
    is one line before anything is written."""
    if getattr(args, "ray", None) is not None:
        from .. import cluster

        ray = cluster.start(args.ray, num_cpus=workers)
        cluster.check_cpus(ray, workers, f"{what} {workers}" if what.startswith("--")
                           else what)


def load_config_of(args: argparse.Namespace) -> Config:
    from ..config import load_config

    return load_config(args.config)


def check_at_least(*limits: tuple[str, int | None, int]) -> None:
    """One line for the first ``(option, value, lowest)`` whose value is below its lowest;
    a value of None (the option left out) passes."""
    from ..errors import CosimError

    for name, value, low in limits:
        if value is not None and value < low:
            raise CosimError(f"{name} must be >= {low}, got {value}")


def check_control(path: str, config: Config) -> None:
    """One clear line now for a Control checkpoint that cannot drive ``config``'s ships."""
    from ..rl.control import load_control

    load_control(path, config)


def check_writable(folder: Path, flag: str) -> Path:
    """``folder`` made if missing and a file written in it and removed, before any work
    whose result would be lost at the end (training, recording): one line if it cannot."""
    import os
    import tempfile

    from ..errors import CosimError

    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".write-test-")
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        why = e.strerror or type(e).__name__
        raise CosimError(f"{flag} {folder}: cannot write there ({why}); give a folder you "
                         "can write, checked before any work starts") from None
    return folder


def writable_file(path: str) -> Path:
    """``path``, once a file can be written there: before hours of evaluation, not after."""
    p = Path(path)
    if p.is_dir():
        raise CosimError(f"--json {path} is a folder; give a file name, e.g. {p / 'eval.json'}")
    if not p.parent.is_dir():
        raise CosimError(f"--json {path}: no folder {p.parent}; create it or give another path")
    if not os.access(p.parent, os.W_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise CosimError(f"--json {path} cannot be written (permission denied); give another path")
    return p
