"""Simulated traffic as AIS NMEA sentences (types 5 and 1, tag-block times): what the
round trip of ``bench ais`` and the tests read back."""

from __future__ import annotations

import math

import numpy as np

from ...cosim.world import Harbour
from .reports import KNOT, checksum
from .tracks import from_local

TYPE_OF_PRESET = {"ferry": 60, "fishing_boat": 30, "tug": 52, "yacht": 36,
                  "angler_boat": 37, "speedboat": 40, "autonomous_ship": 70, "kvlcc2_l7": 80}


def encode_nmea(harbour: Harbour, ids: list[str], presets: list[str], lengths: list[float],
                times: np.ndarray, states: np.ndarray, epoch: float,
                every: float = 10.0) -> list[str]:
    """Simulated traffic as AIS: a type 5 (ship data) per ship, then type 1 position reports
    every ``every`` s, each with a tag block holding its time (``epoch`` + sim time).
    ``states`` (T, N, >=5): north, east, heading, u, v. MMSIs are 200000001, 200000002, ..."""
    from pyais import encode_dict

    lines = []
    for k, (sid, preset, length) in enumerate(zip(ids, presets, lengths)):
        for s in encode_dict({"type": 5, "mmsi": 200000001 + k, "shipname": sid[:20].upper(),
                              "ship_type": TYPE_OF_PRESET.get(preset, 0),
                              "to_bow": int(length // 2), "to_stern": int(length - length // 2),
                              "to_port": 2, "to_starboard": 2},
                             talker_id="AI", sentence_type="VDM", seq_id=k % 10):
            lines.append(_tagged(epoch, s))
    next_t = 0.0
    for t, row in zip(times, states):
        if t + 1e-9 < next_t:
            continue
        next_t = t + every
        lat, lon = from_local(harbour, row[:, :2])
        h, u, v = row[:, 2], row[:, 3], row[:, 4]
        vn, ve = u * np.cos(h) - v * np.sin(h), u * np.sin(h) + v * np.cos(h)
        for k in range(len(ids)):
            sog = float(np.hypot(vn[k], ve[k])) / KNOT
            cog = math.degrees(math.atan2(ve[k], vn[k])) % 360.0
            msg = encode_dict({"type": 1, "mmsi": 200000001 + k, "lat": float(lat[k]),
                               "lon": float(lon[k]), "speed": round(min(sog, 102.2), 1),
                               "course": round(cog, 1) % 360.0,
                               "heading": int(round(math.degrees(h[k]))) % 360,
                               "second": int(t) % 60}, talker_id="AI", sentence_type="VDM")
            lines += [_tagged(epoch + float(t), s) for s in msg]
    return lines


def _tagged(time: float, sentence: str) -> str:
    body = f"c:{int(round(time))}"
    return f"\\{body}*{checksum(body)}\\{sentence}"
