"""run --live: a Foxglove WebSocket client (the `websockets` package, not our code) joins a
running episode, subscribes, and gets /scene and a LocationFix per ship for every step,
each decoded by the schema the server advertised."""

import asyncio
import base64
import json
import struct
import subprocess
import sys

from ilfas_cosim.bus.session import free_port


def _decoder(channel):
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


class _Rejoin(Exception):
    """A subscribed topic stayed silent while the others came: join again, as a viewer's
    refresh does."""


async def _watch(port: int, wanted: int, whole: set | None = None, each: set | None = None,
                 reconnects: int = 0) -> dict:
    """Messages by log time until ``wanted`` log times have arrived (with ``whole``: until
    that many carry every topic of it; with ``each``: until every topic of it has come at
    that many). ``reconnects``: how often to join again when the server drops this client,
    as the Foxglove app does (the SDK drops a client whose control queue fills: a slow
    one, on a loaded machine), or when a topic it subscribed to stays silent."""
    import time

    import websockets

    got: dict = {}
    said: list[str] = []  # what the server said besides data, for the failure's message

    def enough() -> bool:
        if each is not None:
            return all(sum(t in v for v in got.values()) >= wanted for t in each)
        return (len(got) if whole is None else
                sum(set(v) == whole for v in got.values())) >= wanted

    deadline = time.monotonic() + 240.0
    for _ in range(reconnects + 1):
        try:
            await _listen(port, got, enough, deadline, said, rejoin=reconnects > 0)
            return got
        except (websockets.exceptions.ConnectionClosed, _Rejoin) as e:
            said.append(f"rejoined after {type(e).__name__}")
            continue
    raise AssertionError(f"the live view dropped this client {reconnects + 1} times; the "
                         f"server said: {said[-20:]}")


SILENT_S = 20.0  # a subscribed topic this long without a message while others come: rejoin


async def _listen(port: int, got: dict, enough, deadline: float | None = None,
                  said: list | None = None, rejoin: bool = False) -> None:
    import time

    import websockets

    said = [] if said is None else said
    for _ in range(600):  # the episode is starting: the server comes up with the writer
        try:
            ws = await websockets.connect(f"ws://127.0.0.1:{port}",
                                          subprotocols=["foxglove.sdk.v1"])
            break
        except OSError:
            await asyncio.sleep(0.1)
    else:
        raise AssertionError("the live view never came up")
    subs = {}
    by_channel = {}  # channel id -> (topic, decoder), to subscribe again
    heard: dict[str, float] = {}  # topic -> when its last message came on this connection
    joined = time.monotonic()
    async with ws:
        while not enough():
            now = time.monotonic()
            if deadline is not None and now > deadline:
                counts = {}
                for v in got.values():
                    key = ",".join(sorted(v))
                    counts[key] = counts.get(key, 0) + 1
                raise AssertionError(f"not enough whole steps in time; log times by the topics "
                                     f"that came: {counts}; the server said: {said[-20:]}")
            if rejoin and heard and now - joined > SILENT_S:
                silent = {t for t, _ in subs.values()} - set(heard)
                if silent:
                    raise _Rejoin(sorted(silent))
            raw = await asyncio.wait_for(ws.recv(), 30)
            if isinstance(raw, str):
                msg = json.loads(raw)
                if msg["op"] == "advertise":
                    new = []
                    for ch in msg["channels"]:
                        topic = ch["topic"]
                        if topic == "/scene" or topic.endswith("/location"):
                            sid = len(subs) + 1
                            subs[sid] = (topic, _decoder(ch))
                            by_channel[ch["id"]] = subs[sid]
                            new.append({"id": sid, "channelId": ch["id"]})
                    if new:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                else:
                    said.append(raw[:200])
                    # the server refused a subscription (a channel it did not know yet, the
                    # SDK logs "attempted to subscribe to unknown channel"): ask again
                    text = str(msg.get("message", ""))
                    tail = text.rsplit(":", 1)[-1].split()
                    if msg["op"] == "status" and "unknown channel" in text and tail \
                            and tail[0].isdigit():
                        cid = int(tail[0])
                        if cid in by_channel:
                            await asyncio.sleep(0.2)
                            sid = len(subs) + 1
                            subs[sid] = by_channel[cid]
                            await ws.send(json.dumps({"op": "subscribe", "subscriptions":
                                                      [{"id": sid, "channelId": cid}]}))
                continue
            assert raw[0] == 1  # a message data frame
            sid, log_time = struct.unpack_from("<IQ", raw, 1)
            topic, cls = subs[sid]
            heard[topic] = time.monotonic()
            got.setdefault(log_time, {})[topic] = cls.FromString(raw[13:])


def _whole(got: dict, topics: set) -> list:
    """The log times of ``got`` (dicts keep arrival order) from the first step to arrive
    with every topic to the last: the subscriptions are made one advertisement at a time,
    and the watch may end inside a step. An episode's times start again at 0, so arrival,
    not time, orders them. Every step between must be whole."""
    order = list(got)
    whole = [k for k, t in enumerate(order) if set(got[t]) == topics]
    return sorted(order[whole[0]:whole[-1] + 1]) if whole else []


def test_a_client_sees_every_step_of_a_live_run(tmp_path):
    cfg = tmp_path / "config.toml"
    cfg.write_text(f'[simulation]\ndecision_period = 1.0\nmax_time = 240.0\n'
                   f'[recording]\ndir = "{tmp_path / "rec"}"\n')
    port = free_port()
    run = subprocess.Popen([sys.executable, "-m", "ilfas_cosim", "run", "--case", "inward_2",
                            "--config", str(cfg), "--policy", "scripted", "--episodes", "2",
                            "--live", f"127.0.0.1:{port}"], stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    try:
        got = asyncio.run(_watch(port, 60))
        out, err = run.communicate(timeout=120)
    finally:
        run.kill()
        run.wait()
    assert run.returncode == 0, err
    assert f"live view ws://127.0.0.1:{port}" in out
    topics = {"/scene", "/ships/own/location", "/ships/inbound_ferry_1/location",
              "/ships/inbound_trawler_1/location"}
    times = _whole(got, topics)
    assert len(times) > 30
    steps = [b - a for a, b in zip(times, times[1:])]
    assert set(steps) == {1_000_000_000}  # every decision, none missed
    for t in times:
        assert set(got[t]) == topics, t
        scene = got[t]["/scene"]
        assert [e.id for e in scene.entities] == ["own", "inbound_ferry_1", "inbound_trawler_1"]
        fix = got[t]["/ships/own/location"]
        assert 30 < fix.latitude < 40 and 120 < fix.longitude < 135  # off Busan
    # the recording holds the same topics
    assert list((tmp_path / "rec").glob("*/inward_2-ep0000.mcap"))


def test_train_live_shows_one_rollout_slots_episodes(tmp_path):
    case = tmp_path / "open_water.toml"
    case.write_text('name = "open_water"\ndescription = "t"\n[own]\npreset = "autonomous_ship"\n'
                    'start = [-1500.0, -1000.0, 90.0]\nspeed = 2.0\ngoal = [-1500.0, 1000.0]\n')
    cur = tmp_path / "tiny.toml"  # a window it cannot fill: it trains until it is stopped
    cur.write_text(f'name = "tiny"\ndescription = "t"\n[promotion]\nwindow = 100000\n'
                   f'threshold = 0.9\nreplay = 0.0\n[[stages]]\nname = "leg"\n'
                   f'kind = "global"\ncases = {{ "{case}" = 1.0 }}\n')
    port = free_port()
    train = subprocess.Popen([sys.executable, "-m", "ilfas_cosim", "train", "--curriculum",
                              str(cur), "--workers", "1", "--rollout", "128", "--steps",
                              "100000000", "--quiet", "--out", str(tmp_path / "run"), "--live",
                              f"127.0.0.1:{port}"], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    topics = {"/scene", "/ships/own/location"}
    try:  # a budget it cannot finish, stopped once watched: how fast it trains does not matter
        try:
            got = asyncio.run(_watch(port, 10, each=topics, reconnects=5))
        except AssertionError as e:
            train.terminate()
            raise AssertionError(f"{e}; the training said: {train.communicate(60)[1]}") from e
        train.terminate()  # SIGTERM, as Ctrl-C: the trainer saves its checkpoint on the way out
        out, err = train.communicate(timeout=120)
    finally:
        train.kill()
        train.wait()
    assert train.returncode == 130, err
    assert "interrupted at" in err and (tmp_path / "run" / "checkpoint.pt").exists(), err
    # training sails far faster than a run's lockstep, and the SDK drops a slow client's
    # oldest messages when its queue fills (a loaded machine): so a step's two topics need
    # not both arrive here, as they do for run --live. The recording is the lossless path.
    # Each topic comes, decoded by its advertised schema, for the one ship of the case.
    scenes = [v["/scene"] for v in got.values() if "/scene" in v]
    fixes = [v["/ships/own/location"] for v in got.values() if "/ships/own/location" in v]
    assert len(scenes) >= 10 and len(fixes) >= 10
    for scene in scenes:
        assert [e.id for e in scene.entities] == ["own"]
    for fix in fixes:
        assert 30 < fix.latitude < 40 and 120 < fix.longitude < 135
