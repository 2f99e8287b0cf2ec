"""Ray, the distributed engine: a local cluster by default, or one that is already running.

``--ray`` (train, eval, experiment, sweep) starts a one-machine cluster for the command,
sized to this machine's cores, and stops it at exit; ``--ray HOST:PORT`` (or ``auto``) joins a
cluster started with ``ray start --head`` (docs/scaling.md). Ray is optional: without it
every command runs as before on local processes, and ``--ray`` says how to install it.

Every node must hold the project at the same path (a shared folder or the same checkout,
installed into the same Python): the actors load the case files, maps and FMUs by path,
as the local workers do. A node without it fails at its first actor, and
:func:`actor_error` turns Ray's long report into one line.
"""

from __future__ import annotations

import os
import re
import socket
from typing import Any

from .errors import CosimError

LOCAL = "local"  # --ray with no address: a cluster of this machine alone
INSTALL = "pip install 'ilfas-cosim[ray]'"
CONNECT_TIMEOUT_S = 5.0
_joined: str | None = None  # the address this process joined


def ray_module() -> Any:
    """``import ray``, or one line that says how to get it."""
    try:
        import ray
    except ImportError:
        raise CosimError(f"--ray needs the ray package, which is not installed: {INSTALL} "
                         "(or run without --ray)") from None
    return ray


def start(address: str = LOCAL, num_cpus: int | None = None) -> Any:
    """Connect to the cluster at ``address`` (``local``: start one here); returns ``ray``.

    A second call in the same process reuses the connection. An address that does not
    answer is one error line after :data:`CONNECT_TIMEOUT_S`, not Ray's minute of
    retries."""
    global _joined
    ray = ray_module()
    if address != LOCAL:
        check_reachable(address)
    if ray.is_initialized():
        if _joined not in (None, address):
            raise CosimError(f"--ray {address}: this process already runs on the Ray cluster "
                             f"{_joined}; one command uses one cluster")
        return ray
    # the tasks' own output stays in Ray's session logs (/tmp/ray/session_*/logs): a node's
    # traceback would bury the one line the driver prints for it
    kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                              "configure_logging": False}
    os.environ.setdefault("RAY_IGNORE_UNHANDLED_ERRORS", "1")  # the tasks failed with it
    if address == LOCAL:
        # a cluster of its own even when one runs here (Ray would join that); logical CPUs
        # never fewer than the actors asked for, or some would wait forever
        kwargs.update(address="local", num_cpus=max(num_cpus or 0, os.cpu_count() or 1))
    else:
        kwargs["address"] = address
    try:
        ray.init(**kwargs)
    except (ConnectionError, RuntimeError, ValueError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise CosimError(f"--ray {address}: cannot join the Ray cluster ({first}); start one "
                         "with `ray start --head` there, or give --ray alone for a local "
                         "one") from None
    _joined = address
    return ray


def stop() -> None:
    """Leave the cluster (and stop it, if this process started it). A later :func:`start`
    joins or starts one again."""
    global _joined
    ray = ray_module()
    if ray.is_initialized():
        ray.shutdown()
    _joined = None


def check_cpus(ray: Any, wanted: int, what: str) -> None:
    """A cluster with fewer CPUs than ``wanted`` would leave some actors waiting forever;
    ``what`` names who asks (``--workers 4``)."""
    have = int(ray.cluster_resources().get("CPU", 0))
    if have < wanted:
        raise CosimError(f"{what} needs {wanted} CPUs and the Ray cluster has {have}; ask "
                         "for fewer, or add a node (`ray start --address HEAD:PORT` there)")


def check_reachable(address: str, timeout: float = CONNECT_TIMEOUT_S) -> None:
    """``HOST:PORT`` (or ``ray://HOST:PORT``) must accept a TCP connection; ``auto`` is
    Ray's own lookup of a cluster on this machine."""
    if address == "auto":
        return
    target = address.removeprefix("ray://")
    host, sep, port = target.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise CosimError(f"--ray {address}: not an address; give HOST:PORT of the cluster's "
                         "head (ray start --head prints it), auto, or --ray alone for a "
                         "local cluster")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout):
            pass
    except OSError as e:
        raise CosimError(f"--ray {address}: no Ray cluster answers there ({e.strerror or e}"
                         f" within {timeout:g} s); start one with `ray start --head "
                         f"--port {port}` on {host}, or give --ray alone for a local "
                         "one") from None


def actor_error(what: str, error: BaseException) -> CosimError:
    """Ray's exception from ``what`` (an actor or task) as one line. A node that cannot
    import the project is named as such, with the fix."""
    text = str(error)
    missing = re.search(r"No module named '([^']+)'", text)
    if missing:
        return CosimError(f"{what}: a Ray node cannot import {missing.group(1)}; install the "
                          "project with its dependencies on every node, at the same path "
                          "(docs/scaling.md)")
    cause = getattr(error, "cause", None)
    if isinstance(cause, CosimError):  # our own one-line error, raised inside the actor
        return CosimError(f"{what}: {cause}")
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
    return CosimError(f"{what}: {lines[-1] if lines else type(error).__name__}")


def nodes() -> list[str]:
    """The cluster's live nodes, as ``address (N CPUs)``."""
    ray = ray_module()
    return [f"{n['NodeManagerAddress']} ({n['Resources'].get('CPU', 0):g} CPUs)"
            for n in ray.nodes() if n.get("Alive")]
