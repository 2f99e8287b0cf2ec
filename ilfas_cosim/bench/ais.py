"""``cases from-ais`` round trip: traffic this project sails, encoded as AIS NMEA, decoded
back into a case and sailed again. How closely the case ships retrace the recorded tracks
(time-aligned position RMS per ship) says how faithful an imported case is; the target is
10 m.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..cases.ais import encode_nmea, import_ais
from ..config import Config, load_config
from ..cosim.world import load_harbour

if TYPE_CHECKING:
    from ..envs.harbour import HarbourSim

TARGET_RMS = 10.0  # m
EPOCH = 1.7e9  # s: the Unix time the encoded traffic starts at


def sail(case: str, config: Config, policy: str = "scripted") -> dict:
    """One episode of ``case`` in process; every ship's state after each decision."""
    from ..cases.files import load_case_file
    from ..envs.traffic import CaseTraffic
    from ..episodes import LocalAgents, run_episode

    harbour = load_harbour(config.world.map)
    cf = load_case_file(case, harbour)
    traffic = CaseTraffic(cf, config)
    sim = traffic.sim
    times, states = [], []

    def record(step: int, sim_: HarbourSim) -> None:
        times.append(sim_.execution.time)
        states.append(sim_.execution.states.copy())

    summary = run_episode(traffic, LocalAgents(traffic, policy), 0, 0, None, record)
    out = {"ids": list(sim.ids), "presets": [s.vessel.name for s in sim.scenario.ships],
           "lengths": [float(x) for x in sim.length], "time": np.array(times),
           "states": np.array(states), "outcome": summary.outcome, "harbour": harbour}
    sim.close()
    return out


def round_trip(case: str = "inward_2", max_time: float = 900.0, resample: float = 30.0,
               folder: Path | None = None) -> dict:
    """Sail ``case``, write its traffic as NMEA, import it with ``cases from-ais`` (the own
    ship by its MMSI) and sail the import; the per-ship RMS of the time-aligned tracks."""
    config = load_config(overrides={"simulation": {"max_time": max_time}})
    first = sail(case, config)
    with tempfile.TemporaryDirectory() as tmp:
        where = Path(folder or tmp)
        nmea, case_out = where / f"{case}.nmea", where / f"{case}_ais.toml"
        lines = encode_nmea(first["harbour"], first["ids"], first["presets"],
                            first["lengths"], first["time"], first["states"], EPOCH)
        nmea.write_text("\n".join(lines) + "\n")
        import_ais([nmea], first["harbour"], Path(config.world.map), 200000001, case_out,
                   resample_every=resample)
        again = sail(str(case_out), config)
    # the import starts at the first report, i.e. the first sampled time: again's sample k
    # is at the time of first's sample k + 1
    n = min(len(first["time"]) - 1, len(again["time"]))
    rms = {}
    for k, sid in enumerate(first["ids"][1:], start=1):
        d = np.hypot(*(first["states"][1:n + 1, k, :2] - again["states"][:n, k, :2]).T)
        rms[sid] = float(np.sqrt((d ** 2).mean()))
    return {"case": case, "rms": rms, "sentences": len(lines), "decisions": n,
            "imported": again["ids"][1:], "presets": (first["presets"], again["presets"])}


def report(quick: bool = False) -> str:
    r = round_trip(max_time=300.0 if quick else 900.0)
    rows = [f"cases from-ais round trip ({r['case']}, scripted traffic encoded as "
            f"{r['sentences']} NMEA sentences, {r['decisions']} decisions compared; target "
            f"RMS <= {TARGET_RMS:g} m):"]
    for sid, v in r["rms"].items():
        rows.append(f"  {sid:22s} {v:6.1f} m RMS  {'met' if v <= TARGET_RMS else 'missed'}")
    return "\n".join(rows)
