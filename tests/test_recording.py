"""The recorder: its shared-memory ring, and steps that queue up sharing chunks."""

import contextlib
import math
import multiprocessing as mp
import pickle
import threading
from types import SimpleNamespace

import numpy as np
import pytest
from mcap.reader import make_reader

from ilfas_cosim.cases.files import load_case_file
from ilfas_cosim.config import load_config
from ilfas_cosim.cosim.world import load_harbour
from ilfas_cosim.envs.traffic import CaseTraffic
from ilfas_cosim.recording import recorder as rec_mod
from ilfas_cosim.recording import writer as writer_mod
from ilfas_cosim.recording.reader import read_episode
from ilfas_cosim.recording.ring import ByteRing, RingClosed


def test_steps_queued_in_the_pipe_share_chunks_and_all_read_back(tmp_path):
    config, harbour, traffic, obs = _inward_2()
    sim = traffic.sim
    ours, theirs = mp.Pipe()
    rec = object.__new__(rec_mod.Recorder)  # a recorder whose writer runs in a thread
    rec.dir, rec.run_id, rec._conn, rec._episodes, rec._unfinished = tmp_path, "t", ours, {}, 0
    rec._ring = ByteRing(1 << 20)
    rec._proc = SimpleNamespace(is_alive=lambda: True)
    path = rec.start(sim, "inward_2", 0, 0, traffic.case_file.text, config)
    states = []
    for step in range(30):  # queued before the writer runs: it must batch them
        actions = np.ones((len(sim.ids), 2), int)
        rec.step(sim, step, obs, actions, np.zeros(len(sim.ids)), [])
        states.append(sim.execution.states.copy())
        obs, _, _ = sim.step(actions)
    writer = threading.Thread(target=writer_mod.writer_main, args=(theirs, rec._ring.name))
    writer.start()
    assert ours.recv_bytes() == b"ready"
    rec.end({"case": "inward_2", "episode": 0, "steps": 29, "complete": True})
    assert rec.writer_cpu > 0.0  # the writer reports its CPU time for the episode
    rec._ring.put(pickle.dumps({"kind": "stop"}))
    writer.join(10)
    rec._ring.close(unlink=True)
    sim.close()

    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert len(summary.chunk_indexes) < 10  # map + 30 steps: they shared chunks
    ep = read_episode(path)
    assert ep.steps == 29
    np.testing.assert_array_equal(ep.states()[:, 0, :2], np.array(states)[:, 0, :2])


@pytest.mark.parametrize("ordered", [True, False], ids=["x86 order", "fenced"])
def test_the_ring_keeps_records_in_order_across_the_wrap(ordered):
    """On a machine whose stores may be seen out of order the ring fences its counters (a
    C kernel); here both ways give every record, in order."""
    ring = ByteRing(100, ordered=ordered)
    other = ByteRing(name=ring.name, ordered=ordered)  # the reader's side, as in the writer
    assert (ring._fence.__name__ == "_no_fence") == ordered
    try:
        sent, got = [], []
        for k in range(200):
            data = bytes([k % 256]) * (1 + k % 37)
            if ring.capacity - (int(ring._counters[0]) - int(ring._counters[2])) < 4 + len(data):
                while (r := other.get()) is not None:
                    got.append(r)
                other.commit()
            ring.put(data)
            sent.append(data)
        while (r := other.get()) is not None:
            got.append(r)
        assert got == sent
        assert other.get() is None
        with pytest.raises(ValueError, match="does not fit"):
            ring.put(bytes(200))
    finally:
        other.close()
        ring.close(unlink=True)


def test_records_read_but_not_committed_stay_for_the_producer_to_take_back():
    ring = ByteRing(256)
    other = ByteRing(name=ring.name)
    try:
        for k in range(3):
            ring.put(bytes([k]) * 8)
        assert other.get() == bytes(8)
        other.commit()  # the first is safe
        assert other.get() == bytes([1]) * 8  # read, not yet safe when the reader dies
        assert ring.uncommitted() == [bytes([1]) * 8, bytes([2]) * 8]
        # room is only what was committed: fill the ring, read it all, commit nothing
        while ring.capacity - (int(ring._counters[0]) - int(ring._counters[2])) >= 12:
            ring.put(bytes(8))
        while other.get() is not None:
            pass
        with pytest.raises(RingClosed):
            ring.put(bytes(8), alive=lambda: False)
        other.commit()
        ring.put(bytes(8), alive=lambda: False)  # committed: room again
    finally:
        other.close()
        ring.close(unlink=True)


def _inward_2(max_time: float | None = None):
    """inward_2 reset in process: (config, harbour, traffic, first observations)."""
    config = load_config(overrides={"simulation": {"max_time": max_time}} if max_time
                         else None)
    harbour = load_harbour(config.world.map)
    traffic = CaseTraffic(load_case_file("inward_2", harbour), config)
    return config, harbour, traffic, traffic.reset(0)


@contextlib.contextmanager
def _recording_inward_2(tmp_path):
    """inward_2's episode 0 begun on a Recorder: (sim, first observations, recorder, its
    file, keep-everything actions); the recorder and the simulation closed after."""
    config, _, traffic, obs = _inward_2()
    sim = traffic.sim
    rec = rec_mod.Recorder(tmp_path, "t")
    try:
        path = rec.start(sim, "inward_2", 0, 0, traffic.case_file.text, config)
        yield sim, obs, rec, path, np.ones((len(sim.ids), 2), int)
    finally:
        rec.close()
        sim.close()


def test_a_writer_killed_mid_episode_stops_it_and_loses_no_step(tmp_path):
    """kill -9 of the writer process: the next step says so, and the simulator finishes a
    valid file holding every step it handed over, those the writer had not yet written too."""
    import os
    import signal

    from mcap.reader import SeekingReader

    from ilfas_cosim.errors import WriterDied

    with _recording_inward_2(tmp_path) as (sim, obs, rec, path, actions):
        for step in range(writer_mod.CHUNK_STEPS * 3 + 5):  # some steps still in its batch
            rec.step(sim, step, obs, actions, np.zeros(len(sim.ids)), [])
            obs, _, _ = sim.step(actions)
        handed = step + 1
        os.kill(rec._proc.pid, signal.SIGKILL)
        rec._proc.join(10)
        with pytest.raises(WriterDied, match="recording writer died"):
            rec.step(sim, handed, obs, actions, np.zeros(len(sim.ids)), [])
        rec.end({"case": "inward_2", "episode": 0, "outcome": "recorder_lost",
                 "steps": handed - 1})
    ep = read_episode(path)
    assert ep.complete and ep.summary["outcome"] == "recorder_lost"
    assert ep.steps == handed - 1  # rows 0..handed-1: not one step lost
    with open(path, "rb") as fh:  # and the official reader reads it whole, CRCs checked
        reader = SeekingReader(fh, validate_crcs=True)
        assert reader.get_summary() is not None
        states = sum(1 for _, c, _ in reader.iter_messages(topics=["/ships/own/state"]))
    assert states == handed


def _ready_then_die(conn, ring_name, live=None):  # dies before it reads a record
    import time as t

    conn.send_bytes(b"ready")
    t.sleep(1.5)


def test_a_writer_dead_before_its_first_record_still_leaves_every_step(tmp_path,
                                                                     monkeypatch):
    """Everything is still in the ring, the episode's start too: the simulator writes the
    whole file itself, step 0 (at time 0, as the map) included."""
    from ilfas_cosim.errors import WriterDied

    monkeypatch.setattr(rec_mod, "writer_main", _ready_then_die)
    with _recording_inward_2(tmp_path) as (sim, obs, rec, path, actions):
        rec.step(sim, 0, obs, actions, np.zeros(len(sim.ids)), [])  # the reset row, t = 0
        rec._proc.join(10)  # it dies, having read nothing
        with pytest.raises(WriterDied):
            rec.step(sim, 1, obs, actions, np.zeros(len(sim.ids)), [])
        rec.end({"case": "inward_2", "episode": 0, "outcome": "recorder_lost", "steps": 0})
    ep = read_episode(path)
    assert ep.complete and set(ep.attachments) >= {"config.toml", "case.toml", "episode.json"}
    assert "/map" in ep.topics and len(ep.states()) == 1  # the t = 0 row is no map: kept


def _dies_in_the_attachments(conn, ring_name, live=None):
    """Reads the episode's start and dies after writing two of its attachments."""
    import os
    import time as t

    ring = rec_mod.ByteRing(name=ring_name)
    conn.send_bytes(b"ready")
    while (raw := ring.get()) is None:
        t.sleep(0.01)
    job = pickle.loads(raw)
    file = writer_mod.EpisodeFile(job["path"], job["ids"], job["origin"], job["length"],
                                  job["beam"])
    for name, media, data in job["attachments"][:2]:
        file.f.attach(name, media, data)
    os._exit(1)


def test_a_writer_dead_in_the_middle_of_the_attachments_leaves_each_one_once(tmp_path,
                                                                           monkeypatch):
    """The start was not finished, so it is still in the ring: the simulator adds the
    attachments the writer had not written, and the map, once each."""
    from mcap.reader import make_reader

    from ilfas_cosim.errors import WriterDied

    monkeypatch.setattr(rec_mod, "writer_main", _dies_in_the_attachments)
    with _recording_inward_2(tmp_path) as (sim, obs, rec, path, actions):
        rec._proc.join(10)
        with pytest.raises(WriterDied):
            rec.step(sim, 0, obs, actions, np.zeros(len(sim.ids)), [])
        rec.end({"case": "inward_2", "episode": 0, "outcome": "recorder_lost", "steps": 0})
    ep = read_episode(path)
    assert ep.complete and set(ep.attachments) >= {"config.toml", "case.toml", "episode.json"}
    with open(path, "rb") as fh:
        names = [a.name for a in make_reader(fh).iter_attachments()]
    assert len(names) == len(set(names)) == 7  # every one, none twice
    assert ep.topics.get("/map") == 1


def _never_ready(conn, ring_name, live=None):  # a writer that hangs while it starts
    import time
    time.sleep(60)


def test_a_writer_that_never_starts_is_one_error_and_leaves_nothing_behind(tmp_path,
                                                                           monkeypatch):
    from pathlib import Path

    from ilfas_cosim.errors import CosimError

    monkeypatch.setattr(rec_mod, "writer_main", _never_ready)
    monkeypatch.setattr(rec_mod, "WRITER_START_TIMEOUT", 0.5)
    made = []
    real_ring = rec_mod.ByteRing
    monkeypatch.setattr(rec_mod, "ByteRing", lambda size: made.append(real_ring(size))
                        or made[-1])
    before = set(mp.active_children())
    with pytest.raises(CosimError, match="writer process did not start within 0.5 s"):
        rec_mod.Recorder(tmp_path, "r1")
    assert set(mp.active_children()) == before  # the hung writer was killed
    assert not Path("/dev/shm", made[0].shm.name.lstrip("/")).exists()  # ring unlinked


def test_a_full_ring_gives_up_when_the_reader_is_gone():
    ring = ByteRing(64)
    try:
        ring.put(bytes(50))
        with pytest.raises(RingClosed):
            ring.put(bytes(50), alive=lambda: False)
    finally:
        ring.close(unlink=True)


def _protobuf_class(schema):
    """The message class of a protobuf schema's file descriptor set (google.protobuf)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))


def test_the_scene_message_is_a_foxglove_scene_update_with_each_ships_pose_and_colour():
    from ilfas_cosim.recording.topics import foxglove_schemas, scene_update

    name, _, data = foxglove_schemas()["foxglove.SceneUpdate"]
    cls = _protobuf_class(SimpleNamespace(name=name, data=data))
    states = np.zeros((3, 8))
    states[:, 0], states[:, 1], states[:, 2] = [10.0, 20.0, 30.0], [-5.0, 0.5, 7.25], \
        [0.0, math.pi / 2, 1.0]
    length, beam = np.array([20.0, 100.0, 12.5]), np.array([5.0, 16.0, 4.0])
    for active in (np.array([1, 1, 1]), np.array([1, 1, 0])):  # the third ship has ended
        scene = cls.FromString(scene_update(12.25, ["own", "inbound_1", "x%y"], states,
                                            length, beam, active))
        assert len(scene.deletions) == 0
        for k, e in enumerate(scene.entities):
            assert e.id == e.texts[0].text == ["own", "inbound_1", "x%y"][k]
            assert (e.timestamp.seconds, e.timestamp.nanos) == (12, 250_000_000)
            cube = e.cubes[0]
            p = cube.pose.position
            assert (p.x, p.y, p.z) == (states[k, 1], states[k, 0], 0)
            yaw = 0.5 * math.pi - states[k, 2]  # ENU yaw from the NED heading
            assert math.isclose(cube.pose.orientation.z, math.sin(yaw / 2), abs_tol=1e-6)
            assert math.isclose(cube.pose.orientation.w, math.cos(yaw / 2), abs_tol=1e-6)
            assert (cube.size.x, cube.size.y, cube.size.z) == (length[k], beam[k], 4)
            assert math.isclose(cube.color.a, 0.4 if (k == 2 and not active[k]) else 1)
        assert math.isclose(scene.entities[0].cubes[0].color.b, 0.71)  # own is blue


def test_every_message_decodes_by_its_embedded_schema_with_libraries(tmp_path):
    """protobuf (Foxglove's schemas), jsonschema (case events) and mcap-ros2-support (the
    ros2msg CDR topics) decode 100% of a recording's messages; the official reader checks
    every CRC; the LocationFixes are where the states say."""
    import json

    import jsonschema
    from mcap.reader import SeekingReader
    from mcap_ros2.decoder import DecoderFactory

    config, harbour, traffic, obs = _inward_2(max_time=60.0)
    sim = traffic.sim
    rec = rec_mod.Recorder(tmp_path, "t")
    try:
        path = rec.start(sim, "inward_2", 0, 0, traffic.case_file.text, config)
        actions = np.ones((len(sim.ids), 2), int)
        for step in range(20):
            rec.step(sim, step, obs, actions, np.zeros(len(sim.ids)), [])
            obs, _, _ = sim.step(actions)
        rec.end({"case": "inward_2", "episode": 0, "steps": 19, "complete": True})
    finally:
        rec.close()
        sim.close()
    ros2 = DecoderFactory()
    counts, decoded = {}, {}
    with open(path, "rb") as fh:
        reader = SeekingReader(fh, validate_crcs=True)
        for schema, channel, message in reader.iter_messages():
            enc = channel.message_encoding
            if enc == "protobuf":
                value = _protobuf_class(schema).FromString(message.data)
            elif enc == "json":
                value = json.loads(message.data)
                jsonschema.validate(value, json.loads(schema.data))
            else:
                assert enc == "cdr" and schema.encoding == "ros2msg"
                value = ros2.decoder_for(enc, schema)(message.data)
            counts[enc] = counts.get(enc, 0) + 1
            decoded.setdefault(channel.topic, []).append(value)
        total = reader.get_summary().statistics.message_count
    assert sum(counts.values()) == total and set(counts) == {"protobuf", "json", "cdr"}
    ep = read_episode(path)
    fixes = decoded["/ships/own/location"]
    assert len(fixes) == ep.steps + 1
    lat, lon = harbour.lat_lon(ep.states()[:, 0, 0], ep.states()[:, 0, 1])
    np.testing.assert_allclose([f.latitude for f in fixes], lat, atol=1e-9)
    np.testing.assert_allclose([f.longitude for f in fixes], lon, atol=1e-9)
    state = decoded["/ships/own/state"][-1]
    assert math.isclose(state.north, ep.states()[-1, 0, 0])
    assert "features" in json.loads(decoded["/map"][0].geojson)


@contextlib.contextmanager
def _two_in_flight(tmp_path, wait=True):
    """Two inward_2 episodes (seeds 0 and 1) begun on one Recorder through its slots:
    (traffics, first observations, recorder, slots, files); all closed after."""
    config = load_config()
    harbour = load_harbour(config.world.map)
    traffics = [CaseTraffic(load_case_file("inward_2", harbour), config) for _ in range(2)]
    obs = [t.reset(seed) for seed, t in enumerate(traffics)]
    rec = rec_mod.Recorder(tmp_path, "t")
    try:
        slots = [rec.slot(0, wait), rec.slot(1, wait)]
        paths = [s.start(t.sim, "inward_2", k, k, t.case_file.text, config)
                 for k, (s, t) in enumerate(zip(slots, traffics))]
        yield traffics, obs, rec, slots, paths
    finally:
        rec.close()
        for t in traffics:
            t.sim.close()


def test_episodes_in_flight_share_one_writer_and_each_file_holds_its_own_steps(tmp_path):
    states = [[], []]
    with _two_in_flight(tmp_path, wait=False) as (traffics, obs, rec, slots, paths):
        speeds = [np.ones((3, 2), int), np.zeros((3, 2), int)]  # keep / speed up: they differ
        for step in range(writer_mod.CHUNK_STEPS * 2 + 3):  # interleaved, step by step
            for k, (s, t) in enumerate(zip(slots, traffics)):
                s.step(t.sim, step, obs[k], speeds[k], np.zeros(3), [])
                states[k].append(t.sim.execution.states.copy())
                obs[k], _, _ = t.sim.step(speeds[k])
        for k, s in enumerate(slots):
            assert s.end({"case": "inward_2", "episode": k, "steps": step,
                          "complete": True}) == paths[k]
        assert rec._proc.is_alive()  # one writer for both
        rec.finish()  # the ends did not wait; this does
        assert rec._unfinished == 0 and rec.writer_cpu > 0.0
    for k in range(2):
        ep = read_episode(paths[k])
        assert ep.complete and ep.steps == step
        np.testing.assert_array_equal(ep.states(), np.stack(states[k]))
    assert not np.array_equal(read_episode(paths[0]).states(), read_episode(paths[1]).states())


def test_a_writer_killed_with_episodes_in_flight_loses_no_step_of_either(tmp_path):
    import os
    import signal

    with _two_in_flight(tmp_path) as (traffics, obs, rec, slots, paths):
        actions = np.ones((3, 2), int)
        for step in range(writer_mod.CHUNK_STEPS * 3 + 5):
            for k, (s, t) in enumerate(zip(slots, traffics)):
                s.step(t.sim, step, obs[k], actions, np.zeros(3), [])
                obs[k], _, _ = t.sim.step(actions)
        os.kill(rec._proc.pid, signal.SIGKILL)
        rec._proc.join(10)
        for k, s in enumerate(slots):
            s.end({"case": "inward_2", "episode": k, "outcome": "recorder_lost",
                   "steps": step})
    for k in range(2):
        ep = read_episode(paths[k])
        assert ep.complete and ep.summary["outcome"] == "recorder_lost"
        assert ep.steps == step  # rows 0..step: every step handed over, of its own episode
        assert ep.info["seed"] == k
