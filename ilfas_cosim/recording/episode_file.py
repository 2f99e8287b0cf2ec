"""One episode's MCAP file: its channels (the topics of docs/design.md, per ship and
shared), and one decision step written to all of them at once, to the live view too."""

from __future__ import annotations

import json
from typing import TYPE_CHECKING

import numpy as np

from ..cosim.world import lat_lon
from .mcap_file import McapFile
from .topics import (
    CASE_EVENTS_SCHEMA,
    ROS2,
    encode_observations,
    encode_rows,
    foxglove_schemas,
    location_fixes,
    scene_update,
)

if TYPE_CHECKING:
    from pathlib import Path

    from .live import LiveView

PROFILE = "ilfas"
NS_PER_S = 1_000_000_000


class EpisodeFile:
    """The channels of one episode's MCAP file and how a step is written to it."""

    def __init__(self, path: Path, ids: list[str], origin: tuple[float, float],
                 length: np.ndarray, beam: np.ndarray, live: LiveView | None = None) -> None:
        self.f = McapFile(path, profile=PROFILE)
        self.ids = ids
        self.length, self.beam = length, beam  # the hulls, for the scene
        self.origin = origin  # the map's (lat, lon): where the LocationFixes are
        self.live = live
        schema = {name: self.f.schema(f"ilfas_msgs/msg/{name}", "ros2msg", text.encode())
                  for name, (text, _) in ROS2.items()}
        self.per_ship = {}
        for kind, name in (("state", "ShipState"), ("observation", "Observation"),
                           ("sailing_action", "SailingAction"), ("control", "Control"),
                           ("reward", "Reward")):
            self.per_ship[kind] = [self.f.channel(f"/ships/{sid}/{kind}", "cdr", schema[name])
                                   for sid in ids]
        self.environment = self.f.channel("/environment", "cdr", schema["Environment"])
        events = self.f.schema("ilfas.CaseEvents", "jsonschema",
                               json.dumps(CASE_EVENTS_SCHEMA).encode())
        self.events = self.f.channel("/case/events", "json", events)
        fox = {name: self.f.schema(*spec) for name, spec in foxglove_schemas().items()}
        self.location = [self.f.channel(f"/ships/{sid}/location", "protobuf",
                                        fox["foxglove.LocationFix"]) for sid in ids]
        self.scene = self.f.channel("/scene", "protobuf", fox["foxglove.SceneUpdate"])
        self.map = self.f.channel("/map", "protobuf", fox["foxglove.GeoJSON"])
        dt = {name: spec[1] for name, spec in ROS2.items()}
        n = len(ids)
        self._rows = {name: np.zeros(n, dt[name]) for name in
                      ("ShipState", "SailingAction", "Control", "Reward")}
        self._env = np.zeros(1, dt["Environment"])
        # float64 views of the all-float64 records, written as blocks per step
        self._state_cols = self._rows["ShipState"].view(np.float64).reshape(n, -1)
        self._env_cols = self._env.view(np.float64).reshape(1, -1)
        self._channels = [c for kind in ("state", "observation", "sailing_action", "control",
                                         "reward") for c in self.per_ship[kind]]
        self._channels += [self.environment, self.events, self.scene, *self.location]
        if live is not None:  # the same topics and schemas, served as they are written
            schemas = {sc.id: sc for sc in self.f.schemas()}
            by_id = {c.id: c for c in self.f.channels()}

            def served(cid: int) -> object:
                c, sc = by_id[cid], schemas[by_id[cid].schema_id]
                return live.channel(c.topic, (sc.name, sc.encoding, sc.data),
                                    c.message_encoding)

            self._live = [served(c) for c in self._channels]
            self._live_map = served(self.map)

    def write_map(self, data: bytes) -> None:
        self.f.add_step(0, [self.map], [data])
        if self.live is not None:
            self.live.publish([self._live_map], [data], 0)

    def write_step(self, s: dict) -> None:
        t = s["time"]
        rows = self._rows
        st = rows["ShipState"]
        self._state_cols[:, 0] = t  # ShipState is all float64: one block, not nine fields
        self._state_cols[:, 1:] = s["states"]
        sa = rows["SailingAction"]
        sa["time"] = t
        sa["target_speed"], sa["target_heading"] = s["targets"][:, 0], s["targets"][:, 1]
        sa["speed_action"], sa["heading_action"] = s["actions"][:, 0], s["actions"][:, 1]
        co = rows["Control"]
        co["time"] = t
        co["rudder_cmd"], co["propeller_cmd"] = s["commands"][:, 0], s["commands"][:, 1]
        co["mooring"] = s["mooring"]
        rw = rows["Reward"]
        rw["time"], rw["reward"], rw["active"], rw["outcome"] = \
            t, s["rewards"], s["active"], s["outcome"]
        env = self._env
        self._env_cols[0, 0] = t
        self._env_cols[0, 1:] = s["environment"]
        payloads = (encode_rows("ShipState", st) + encode_observations(t, s["obs"])
                    + encode_rows("SailingAction", sa) + encode_rows("Control", co)
                    + encode_rows("Reward", rw) + encode_rows("Environment", env))
        payloads.append(json.dumps({"step": s["step"], "time": t, "goals": s["goals"].tolist(),
                                    "events": s["events"]}).encode())
        payloads.append(scene_update(t, self.ids, s["states"], self.length, self.beam,
                                     s["active"]))
        lat, lon = lat_lon(self.origin, s["states"][:, 0], s["states"][:, 1])
        payloads += location_fixes(t, self.ids, lat, lon)
        self.f.add_step(int(round(t * NS_PER_S)), self._channels, payloads)
        if self.live is not None:
            self.live.publish(self._live, payloads, int(round(t * NS_PER_S)))
