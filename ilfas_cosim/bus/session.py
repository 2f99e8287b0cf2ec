"""Opening zenoh sessions as shared/DESIGN.md fixes them, and the key expressions.

Defaults: peer mode, listening on loopback only, multicast scouting off, so nothing leaves
the machine unless ``[bus] listen`` / ``connect`` name other hosts. The simulator listens;
the other nodes connect to it (``ilfas-cosim run`` hands them its endpoint).
"""

from __future__ import annotations

import json
import socket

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


def open_session(listen: list[str], connect: list[str]) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer"))
    conf.insert_json5("listen/endpoints", json.dumps(listen))
    conf.insert_json5("connect/endpoints", json.dumps(connect))
    conf.insert_json5("scouting/multicast/enabled", "false")
    try:
        return zenoh.open(conf)
    except Exception as e:  # zenoh raises ZError with the transport's reason
        reason = str(e).splitlines()[0] if str(e) else type(e).__name__
        where = ", ".join(listen) or ", ".join(connect)
        hint = ("the port is taken: pick another in [bus] listen, or tcp/127.0.0.1:0 for "
                "any free one") if "in use" in reason.lower() else "check [bus] in the config"
        raise BusError(f"cannot open the zenoh bus on {where}: {reason}; {hint}") from None
