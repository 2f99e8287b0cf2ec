"""Opening zenoh sessions as docs/running.md describes them, and the key expressions.

Defaults: peer mode, listening on loopback only, multicast scouting off, so nothing leaves
the machine unless ``[bus] listen`` / ``connect`` name other hosts. The simulator listens;
the other nodes connect to it (``ilfas-cosim run`` hands them its endpoint).

A run is private: ``run`` makes a user and password of its own (:func:`new_credentials`),
in a file of mode 0600 in a folder of mode 0700, and hands the file's path to its nodes in
``$ILFAS_BUS_AUTH`` (the environment, which other users cannot read; never the command
line). Every session of the run then authenticates with them (zenoh's user-password
authentication), so a process without them cannot open a transport to the run's nodes:
it neither reads nor publishes anything of the run.
"""

from __future__ import annotations

import json
import os
import secrets
import socket
import stat
import tempfile
from pathlib import Path

import zenoh

from ..errors import CosimError


class BusError(CosimError):
    """The bus could not be opened or a node was lost."""


def keys(run_id: str) -> dict[str, str]:
    base = f"ilfas/{run_id}"
    return {"obs": f"{base}/sim/obs", "act": f"{base}/policy/*/act",
            "events": f"{base}/case/events", "episode": f"{base}/episode",
            "alive": f"{base}/alive/*", "base": base}


def act_key(run_id: str, name: str) -> str:
    return f"ilfas/{run_id}/policy/{name}/act"


def alive_key(run_id: str, node: str) -> str:
    return f"ilfas/{run_id}/alive/{node}"


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def resolve_listen(endpoints: list[str]) -> list[str]:
    """``tcp/127.0.0.1:0`` becomes a concrete free port (the others need to know it)."""
    out = []
    for ep in endpoints:
        if ep.startswith("tcp/") and ep.endswith(":0"):
            host = ep[len("tcp/"):-len(":0")]
            ep = f"tcp/{host}:{free_port(host)}"
        out.append(ep)
    return out


AUTH_ENV = "ILFAS_BUS_AUTH"  # the path of a run's credentials file, for its nodes


def new_credentials() -> Path:
    """A fresh user:password for one run, in a new folder only this user can enter."""
    folder = Path(tempfile.mkdtemp(prefix="ilfas-bus-"))  # mode 0700
    path = folder / "credentials"
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as fh:
        fh.write(f"run-{secrets.token_hex(4)}:{secrets.token_urlsafe(24)}\n")
    return path


def _credentials(path: str) -> tuple[str, str]:
    p = Path(path)
    try:
        st = p.stat()
        user, _, password = p.read_text().strip().partition(":")
    except OSError as e:
        raise BusError(f"the bus credentials {p} cannot be read ({e.strerror}); start the "
                       f"nodes with 'ilfas-cosim run', or unset {AUTH_ENV}") from None
    if st.st_uid != os.getuid() or st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise BusError(f"the bus credentials {p} are readable by others (mode "
                       f"{stat.S_IMODE(st.st_mode):o}) or not yours: 'chmod 600 {p}'")
    if not user or not password:
        raise BusError(f"the bus credentials {p} are not one line USER:PASSWORD")
    return user, password


def open_session(listen: list[str], connect: list[str]) -> zenoh.Session:
    """A peer session; with ``$ILFAS_BUS_AUTH`` set, one that only the run's nodes reach."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer"))
    conf.insert_json5("listen/endpoints", json.dumps(listen))
    conf.insert_json5("connect/endpoints", json.dumps(connect))
    conf.insert_json5("scouting/multicast/enabled", "false")
    auth = os.environ.get(AUTH_ENV)
    if auth:
        user, password = _credentials(auth)
        conf.insert_json5("transport/auth/usrpwd", json.dumps(
            {"user": user, "password": password, "dictionary_file": auth}))
    try:
        return zenoh.open(conf)
    except Exception as e:  # zenoh raises ZError with the transport's reason
        reason = str(e).splitlines()[0] if str(e) else type(e).__name__
        where = ", ".join(listen) or ", ".join(connect)
        hint = ("the port is taken: pick another in [bus] listen, or tcp/127.0.0.1:0 for "
                "any free one") if "in use" in reason.lower() else "check [bus] in the config"
        raise BusError(f"cannot open the zenoh bus on {where}: {reason}; {hint}") from None


POLICY_NAMES = ("all", "own", "neighbours")


def node_names(policies: list[str]) -> tuple[str, ...]:
    """The nodes a simulator waits for, given ``[bus] policies``."""
    return ("orchestrator", *(f"policy_{p}" for p in policies))


class NodeSession:
    """One node's session: its publishers, its liveliness token, the run's keys."""

    def __init__(self, run_id: str, node: str, listen: list[str], connect: list[str]) -> None:
        self.run_id, self.node = run_id, node
        self.keys = keys(run_id)
        self.session = open_session(listen, connect)
        self.token = None

    def publisher(self, key: str) -> zenoh.Publisher:
        return self.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                              express=True)

    def announce(self) -> None:
        self.token = self.session.liveliness().declare_token(alive_key(self.run_id, self.node))

    def close(self) -> None:
        try:
            if self.token is not None:
                self.token.undeclare()
            self.session.close()
        except Exception:  # noqa: BLE001 - best effort on the way out
            pass
