"""Topics of an episode recording, their schemas and encodings (docs/design.md).

High-rate per-ship topics are ROS 2 message definitions (``ros2msg`` schemas) with CDR
encoding: a registered schema Foxglove and the ``mcap`` tools decode, and fixed little-endian
layouts that numpy writes for all ships at once. Case events are JSON with a JSON schema;
``/scene`` and ``/map`` use Foxglove's own schemas so the file opens on its 3D and Map panels.

| topic | schema | per step |
| --- | --- | --- |
| ``/ships/<id>/state`` | ``ilfas_msgs/msg/ShipState`` | one per ship |
| ``/ships/<id>/observation`` | ``ilfas_msgs/msg/Observation`` | one per ship |
| ``/ships/<id>/sailing_action`` | ``ilfas_msgs/msg/SailingAction`` | one per ship |
| ``/ships/<id>/control`` | ``ilfas_msgs/msg/Control`` | one per ship |
| ``/ships/<id>/reward`` | ``ilfas_msgs/msg/Reward`` | one per ship |
| ``/environment`` | ``ilfas_msgs/msg/Environment`` | one |
| ``/case/events`` | ``ilfas.CaseEvents`` (JSON) | one |
| ``/scene`` | ``foxglove.SceneUpdate`` (JSON) | one |
| ``/map`` | ``foxglove.GeoJSON`` (JSON) | once, at the start |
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

# Foxglove's schemas, reduced to the fields we write (Foxglove reads them by name)
SCENE_UPDATE_SCHEMA = {"title": "foxglove.SceneUpdate", "type": "object",
                       "properties": {"deletions": {"type": "array"},
                                      "entities": {"type": "array"}}}
GEOJSON_SCHEMA = {"title": "foxglove.GeoJSON", "type": "object",
                  "properties": {"geojson": {"type": "string"}}}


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


_ENTITY = ('{{"timestamp":{{"sec":{sec},"nsec":{nsec}}},"frame_id":"harbour","id":"{id}",'
           '"lifetime":{{"sec":0,"nsec":0}},"frame_locked":false,"metadata":[],'
           '"cubes":[{{"pose":{{"position":{{"x":{x:.3f},"y":{y:.3f},"z":0}},'
           '"orientation":{{"x":0,"y":0,"z":{qz:.6f},"w":{qw:.6f}}}}},'
           '"size":{{"x":{L:.2f},"y":{B:.2f},"z":4}},"color":{colour}}}],'
           '"texts":[{{"pose":{{"position":{{"x":{x:.3f},"y":{y:.3f},"z":8}},'
           '"orientation":{{"x":0,"y":0,"z":0,"w":1}}}},"billboard":true,"font_size":12,'
           '"scale_invariant":true,"color":{{"r":0,"g":0,"b":0,"a":1}},"text":"{id}"}}]}}')
_OWN = '{"r":0.1,"g":0.37,"b":0.71,"a":1}'
_OTHER = '{"r":0.2,"g":0.2,"b":0.2,"a":1}'
_ENDED = '{"r":0.2,"g":0.2,"b":0.2,"a":0.4}'


def _ship_templates(ids: tuple[str, ...], length: tuple[float, ...], beam: tuple[float, ...]
                    ) -> list[tuple[str, str]]:
    """Per ship, its entity with everything but time and pose filled in: (sailing, ended)."""
    out = []
    for k, sid in enumerate(ids):
        pair = []
        for colour in (_OWN if k == 0 else _OTHER, _OWN if k == 0 else _ENDED):
            text = _ENTITY.format(sec=0, nsec=0, id=sid, x=0.0, y=0.0, qz=0.0, qw=0.0,
                                  L=length[k], B=beam[k], colour=colour).replace("%", "%%")
            for fixed, varying in (('"sec":0,"nsec":0},"frame_id"',
                                    '"sec":%(sec)d,"nsec":%(nsec)d},"frame_id"'),
                                   ('"x":0.000,"y":0.000,', '"x":%(x).3f,"y":%(y).3f,'),
                                   ('"z":0.000000,"w":0.000000', '"z":%(qz).6f,"w":%(qw).6f')):
                assert fixed in text, fixed
                text = text.replace(fixed, varying)
            pair.append(text)
        out.append((pair[0], pair[1]))
    return out


_TEMPLATES: dict[tuple, list[tuple[str, str]]] = {}


def scene_update(time: float, ids: list[str], states: np.ndarray, length: np.ndarray,
                 beam: np.ndarray, active: np.ndarray) -> bytes:
    """Ships as boxes in the ``harbour`` frame (ENU: x east, y north), for Foxglove's 3D
    panel. This is the biggest message of a step, so each ship's entity is formatted once
    per set of ships and only its time and pose per step."""
    key = (tuple(ids), tuple(length.tolist()), tuple(beam.tolist()))
    templates = _TEMPLATES.get(key)
    if templates is None:
        if len(_TEMPLATES) > 64:  # one entry per episode's ship set; keep a long run bounded
            _TEMPLATES.clear()
        templates = _TEMPLATES[key] = _ship_templates(*key)
    sec = int(time)
    nsec = int(round((time - sec) * 1e9))
    parts = []
    for k, (sailing, ended) in enumerate(templates):
        yaw = 0.5 * math.pi - float(states[k, 2])
        parts.append((sailing if active[k] else ended) % {
            "sec": sec, "nsec": nsec, "x": states[k, 1], "y": states[k, 0],
            "qz": math.sin(0.5 * yaw), "qw": math.cos(0.5 * yaw)})
    return ('{"deletions":[],"entities":[' + ",".join(parts) + "]}").encode()
