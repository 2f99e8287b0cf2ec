"""Topics of an episode recording, their schemas and encodings (docs/design.md).

High-rate per-ship topics are ROS 2 message definitions (``ros2msg`` schemas) with CDR
encoding: a registered schema Foxglove and the ``mcap`` tools decode, and fixed little-endian
layouts that numpy writes for all ships at once. Case events are JSON with a JSON schema.
``/scene``, ``/map`` and each ship's ``location`` are Foxglove's published schemas in full
(protobuf, the file descriptor sets the Foxglove SDK ships, encoded by the SDK), so the
file opens on Foxglove's 3D and Map panels and any protobuf tool decodes them.

| topic | schema | per step |
| --- | --- | --- |
| ``/ships/<id>/state`` | ``ilfas_msgs/msg/ShipState`` | one per ship |
| ``/ships/<id>/observation`` | ``ilfas_msgs/msg/Observation`` | one per ship |
| ``/ships/<id>/sailing_action`` | ``ilfas_msgs/msg/SailingAction`` | one per ship |
| ``/ships/<id>/control`` | ``ilfas_msgs/msg/Control`` | one per ship |
| ``/ships/<id>/reward`` | ``ilfas_msgs/msg/Reward`` | one per ship |
| ``/environment`` | ``ilfas_msgs/msg/Environment`` | one |
| ``/case/events`` | ``ilfas.CaseEvents`` (JSON) | one |
| ``/ships/<id>/location`` | ``foxglove.LocationFix`` (protobuf) | one per ship |
| ``/scene`` | ``foxglove.SceneUpdate`` (protobuf) | one |
| ``/map`` | ``foxglove.GeoJSON`` (protobuf) | once, at the start |
"""

from __future__ import annotations

import math

import numpy as np

SCHEMA_VERSION = 1
CDR_HEADER = b"\x00\x01\x00\x00"  # little-endian plain CDR

ROS2 = {  # name -> (ros2msg definition, numpy dtype of the CDR body after the header)
    "ShipState": ("""# hull state at the end of a decision (NED, SI, radians)
float64 time
float64 north
float64 east
float64 heading
float64 u
float64 v
float64 r
float64 rudder
float64 propeller
""", np.dtype([("time", "<f8"), ("north", "<f8"), ("east", "<f8"), ("heading", "<f8"),
                ("u", "<f8"), ("v", "<f8"), ("r", "<f8"), ("rudder", "<f8"),
                ("propeller", "<f8")])),
    "SailingAction": ("""# the Sailing decision taken at this step and the targets it set
float64 time
float64 target_speed
float64 target_heading
uint8 speed_action    # 0 speed up, 1 keep, 2 speed down
uint8 heading_action  # 0 left, 1 keep, 2 right
""", np.dtype([("time", "<f8"), ("target_speed", "<f8"), ("target_heading", "<f8"),
               ("speed_action", "u1"), ("heading_action", "u1")])),
    "Control": ("""# what the hull received: rudder and propeller commands, mooring
float64 time
float64 rudder_cmd
float64 propeller_cmd
float64 mooring
""", np.dtype([("time", "<f8"), ("rudder_cmd", "<f8"), ("propeller_cmd", "<f8"),
               ("mooring", "<f8")])),
    "Reward": ("""# reward of this step; outcome 0 while sailing, else 1 + index of the outcome
float64 time
float64 reward
uint8 active
uint8 outcome
""", np.dtype([("time", "<f8"), ("reward", "<f8"), ("active", "u1"), ("outcome", "u1")])),
    "Environment": ("""# the environment plug-in's outputs the hulls received
float64 time
float64 current_north
float64 current_east
float64 wind_speed
float64 wind_from
float64 wave_height
float64 wave_period
float64 wave_from
""", np.dtype([("time", "<f8"), ("current_north", "<f8"), ("current_east", "<f8"),
               ("wind_speed", "<f8"), ("wind_from", "<f8"), ("wave_height", "<f8"),
               ("wave_period", "<f8"), ("wave_from", "<f8")])),
    "Observation": ("""# the Sailing observation (paper Formula 1), layout in envs/sailing.py
float64 time
float32[] values
""", None),
}

CASE_EVENTS_SCHEMA = {
    "title": "ilfas.CaseEvents", "type": "object",
    "properties": {
        "step": {"type": "integer"}, "time": {"type": "number"},
        "goals": {"type": "array", "items": {"type": "array", "items": {"type": "number"}}},
        "events": {"type": "array", "items": {"type": "object", "properties": {
            "time": {"type": "number"}, "ship": {"type": "string"}, "case": {"type": "string"},
            "kind": {"type": "string"}, "event": {"type": "integer"},
            "name": {"type": "string"},
            "waypoint": {"type": "array", "items": {"type": "number"}}}}}}}



def foxglove_schemas() -> dict[str, tuple[str, str, bytes]]:
    """name -> (name, encoding, data) of the Foxglove schemas we write, from the SDK."""
    from foxglove.messages import GeoJson, LocationFix, SceneUpdate

    out = {}
    for cls in (SceneUpdate, GeoJson, LocationFix):
        sch = cls.get_schema()
        out[sch.name] = (sch.name, sch.encoding, bytes(sch.data))
    return out


def decode(name: str, data: bytes) -> np.ndarray:
    """One CDR message body back into its numpy record (Observation: a float32 vector)."""
    if name == "Observation":
        n = int(np.frombuffer(data, "<u4", 1, offset=4 + 8)[0])
        return np.frombuffer(data, "<f4", n, offset=4 + 12)
    return np.frombuffer(data, ROS2[name][1], 1, offset=4)[0]


def encode_rows(name: str, rows: np.ndarray) -> list[bytes]:
    """One CDR message per row of a structured array of ``ROS2[name]``'s dtype."""
    body = rows.tobytes()
    size = rows.dtype.itemsize
    return [CDR_HEADER + body[k * size:(k + 1) * size] for k in range(len(rows))]


def encode_observations(time: float, obs: np.ndarray) -> list[bytes]:
    n = obs.shape[1]
    head = CDR_HEADER + np.array([time], "<f8").tobytes() + np.array([n], "<u4").tobytes()
    body = np.ascontiguousarray(obs, "<f4").tobytes()
    size = 4 * n
    return [head + body[k * size:(k + 1) * size] for k in range(len(obs))]


_OWN, _OTHER, _ENDED = (0.1, 0.37, 0.71, 1.0), (0.2, 0.2, 0.2, 1.0), (0.2, 0.2, 0.2, 0.4)


def _stamp(time: float):
    from foxglove.messages import Timestamp

    sec = int(time)
    return Timestamp(sec=sec, nsec=int(round((time - sec) * 1e9)))


def scene_update(time: float, ids: list[str], states: np.ndarray, length: np.ndarray,
                 beam: np.ndarray, active: np.ndarray) -> bytes:
    """Ships as labelled boxes in the ``harbour`` frame (ENU: x east, y north), for
    Foxglove's 3D panel: a ``foxglove.SceneUpdate``; an ended ship is faded."""
    from foxglove.messages import (
        Color,
        CubePrimitive,
        Duration,
        Pose,
        Quaternion,
        SceneEntity,
        SceneUpdate,
        TextPrimitive,
        Vector3,
    )

    stamp, entities = _stamp(time), []
    for k, sid in enumerate(ids):
        yaw = 0.5 * math.pi - float(states[k, 2])  # ENU yaw from the NED heading
        x, y = float(states[k, 1]), float(states[k, 0])
        r, g, b, a = _OWN if k == 0 else (_OTHER if active[k] else _ENDED)
        cube = CubePrimitive(
            pose=Pose(position=Vector3(x=x, y=y, z=0.0),
                      orientation=Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * yaw),
                                             w=math.cos(0.5 * yaw))),
            size=Vector3(x=float(length[k]), y=float(beam[k]), z=4.0),
            color=Color(r=r, g=g, b=b, a=a))
        label = TextPrimitive(
            pose=Pose(position=Vector3(x=x, y=y, z=8.0),
                      orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
            billboard=True, font_size=12.0, scale_invariant=True,
            color=Color(r=0.0, g=0.0, b=0.0, a=1.0), text=sid)
        entities.append(SceneEntity(timestamp=stamp, frame_id="harbour", id=sid,
                                    lifetime=Duration(sec=0, nsec=0), cubes=[cube],
                                    texts=[label]))
    return SceneUpdate(entities=entities).encode()


def location_fixes(time: float, ids: list[str], lat: np.ndarray, lon: np.ndarray
                   ) -> list[bytes]:
    """One ``foxglove.LocationFix`` per ship (WGS84 from the map's origin), for the Map
    panel."""
    from foxglove.messages import LocationFix

    stamp = _stamp(time)
    return [LocationFix(timestamp=stamp, frame_id=sid, latitude=float(a), longitude=float(o),
                        altitude=0.0).encode() for sid, a, o in zip(ids, lat, lon)]


def map_message(geojson: str) -> bytes:
    """The chart as a ``foxglove.GeoJSON``."""
    from foxglove.messages import GeoJson

    return GeoJson(geojson=geojson).encode()
