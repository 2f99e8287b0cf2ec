"""The live view: the recording's topics served over the Foxglove WebSocket protocol.

``run --live HOST:PORT`` has the recording writer, a process of its own off the
simulation's critical path, also publish every message it writes, with the same topics
and the same schemas, through the Foxglove SDK's WebSocket server. Foxglove (the app or
the browser) connects to ``ws://HOST:PORT`` and shows the episode as it is sailed:
``docs/foxglove/`` holds a layout. A channel is made the first time its topic is written
and kept across episodes, so a client stays subscribed from one episode to the next.
Live off, nothing here is imported.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ..envs.harbour import HarbourSim


class LiveView:
    """A Foxglove WebSocket server and one channel per topic written."""

    def __init__(self, host: str, port: int, name: str) -> None:
        import foxglove

        self._foxglove = foxglove
        self.context = foxglove.Context()
        self.server = foxglove.start_server(name=name, host=host, port=port,
                                            context=self.context)
        self._channels: dict[str, object] = {}

    def channel(self, topic: str, schema: tuple[str, str, bytes], encoding: str) -> object:
        ch = self._channels.get(topic)
        if ch is None:
            name, schema_encoding, data = schema
            ch = self._channels[topic] = self._foxglove.Channel(
                topic, schema=self._foxglove.Schema(name=name, encoding=schema_encoding,
                                                    data=data),
                message_encoding=encoding, context=self.context)
        return ch

    def publish(self, channels: list, payloads: list[bytes], log_time: int) -> None:
        for ch, data in zip(channels, payloads):
            ch.log(data, log_time=log_time)

    def close(self) -> None:
        self.server.stop()


def parse_endpoint(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (or ``PORT``) for ``--live``; loopback unless a host is named."""
    from ..errors import ConfigError

    host, _, port = text.rpartition(":")
    try:
        number = int(port)
    except ValueError:
        number = -1
    if not 0 < number < 65536:
        raise ConfigError(f"--live {text}: give HOST:PORT, e.g. 127.0.0.1:8765")
    return host or "127.0.0.1", number


class LiveFeed:
    """``train --live``: one rollout slot's episodes as they are sailed, as ``/map``,
    ``/scene`` and each ship's ``/ships/<id>/location`` (the recording's Foxglove topics)."""

    def __init__(self, host: str, port: int, name: str) -> None:
        from .topics import foxglove_schemas

        self.view = LiveView(host, port, name)
        self.schemas = foxglove_schemas()
        self.ids: list[str] = []

    def start(self, sim: HarbourSim) -> None:
        """A new episode: its chart, and channels for its ships."""
        import json

        from .topics import map_message

        self.ids = list(sim.ids)
        self.origin = (sim.harbour.origin_lat, sim.harbour.origin_lon)
        fox = self.schemas
        self._scene = self.view.channel("/scene", fox["foxglove.SceneUpdate"], "protobuf")
        self._where = [self.view.channel(f"/ships/{sid}/location", fox["foxglove.LocationFix"],
                                         "protobuf") for sid in self.ids]
        chart = self.view.channel("/map", fox["foxglove.GeoJSON"], "protobuf")
        self.view.publish([chart], [map_message(json.dumps(sim.harbour.to_wgs84()))], 0)

    def step(self, sim: HarbourSim) -> None:
        from ..cosim.world import lat_lon
        from .topics import location_fixes, scene_update

        ex = sim.execution
        t = int(round(ex.time * 1e9))
        states = ex.states
        scene = scene_update(ex.time, self.ids, states, sim.length, sim.beam, sim.active)
        lat, lon = lat_lon(self.origin, states[:, 0], states[:, 1])
        self.view.publish([self._scene, *self._where],
                          [scene, *location_fixes(ex.time, self.ids, lat, lon)], t)

    def close(self) -> None:
        self.view.close()
