"""The product's main job: a case as separate processes on zenoh (127.0.0.1 only), every
episode to MCAP, replay, and what happens when a node dies."""

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import zenoh
from mcap.reader import make_reader

from ilfas_cosim.bus.codec import decode, encode
from ilfas_cosim.bus.session import free_port, open_session
from ilfas_cosim.cli import main
from ilfas_cosim.recording.reader import read_episode

SHIPS = ["own", "inbound_ferry_1", "inbound_trawler_1"]
PER_SHIP = ("state", "observation", "sailing_action", "control", "reward", "location")
TOPICS = {f"/ships/{s}/{k}" for s in SHIPS for k in PER_SHIP} | {
    "/environment", "/case/events", "/scene", "/map"}


def _short_config(folder):
    """240 one-second decisions, recorded into ``folder / "rec"``."""
    path = folder / "config.toml"
    path.write_text(f'[simulation]\ndecision_period = 1.0\nmax_time = 240.0\n'
                    f'[recording]\ndir = "{folder / "rec"}"\n')
    return path


@pytest.fixture()
def config(tmp_path):
    return _short_config(tmp_path)


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """One scripted ``inward_2`` episode of 240 steps, shared by the replay tests (read only)."""
    tmp = tmp_path_factory.mktemp("recording")
    cfg = _short_config(tmp)
    assert main(["run", "--case", "inward_2", "--config", str(cfg), "--policy", "scripted"]) == 0
    return next((tmp / "rec").glob("*/inward_2-ep0000.mcap"))


@pytest.fixture()
def split_config(tmp_path, config):
    """The autonomous ship's policy and the neighbours' in two processes."""
    path = tmp_path / "split.toml"
    path.write_text(config.read_text() + '[bus]\npolicies = ["own", "neighbours"]\n')
    return path


def _nodes(config, run_id, port, counter, episodes=1, extra_sim=(), policies=("all",)):
    ep = f"tcp/127.0.0.1:{port}"
    extra_sim = (*extra_sim, "--connect", counter.endpoint)
    base = [sys.executable, "-m", "ilfas_cosim"]
    common = ["--config", str(config), "--run-id", run_id]
    sim = subprocess.Popen([*base, "sim", *common, "--case", "inward_2", "--episodes",
                            str(episodes), "--listen", ep, *extra_sim],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    others = {name: subprocess.Popen([*base, *args, *common, "--connect", ep],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
              for name, args in (("orchestrator", ["orchestrator"]),
                                 *((p, ["policy", "--name", p, "--policy", "scripted"])
                                   for p in policies))}
    return sim, others


class _Counter:
    """An outside observer on the bus, listening before the simulator starts (which then
    connects to it): counts the simulator's step messages."""

    def __init__(self, run_id, port):
        self.endpoint = f"tcp/127.0.0.1:{port}"
        self.session = open_session([self.endpoint], [])
        self.steps = 0
        self.kinds = set()
        self.event = threading.Event()
        self.sub = self.session.declare_subscriber(f"ilfas/{run_id}/sim/obs", self._on)

    def _on(self, sample):
        header, _ = decode(sample.payload.to_bytes())
        self.kinds.add(header["kind"])
        if header["kind"] == "step":
            self.steps += 1
            if self.steps >= 50:
                self.event.set()

    def close(self):
        self.session.close()


def _stop(procs):
    for p in procs:
        if p.poll() is None:
            p.terminate()
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()


def test_run_inward_2_two_episodes_writes_two_complete_recordings(config, tmp_path, capsys):
    assert main(["run", "--case", "inward_2", "--episodes", "2", "--config", str(config),
                 "--policy", "scripted"]) == 0
    out = capsys.readouterr().out
    assert "episode 0:" in out and "episode 1:" in out and "recordings:" in out
    files = sorted((tmp_path / "rec").glob("*/inward_2-ep*.mcap"))
    assert [f.name for f in files] == ["inward_2-ep0000.mcap", "inward_2-ep0001.mcap"]
    for f in files:
        with open(f, "rb") as fh:
            reader = make_reader(fh)
            summary = reader.get_summary()
            counts = {summary.channels[c].topic: n
                      for c, n in summary.statistics.channel_message_counts.items()}
            assert set(counts) == TOPICS
            steps = int(next(reader.iter_metadata()).metadata["steps"])
            assert steps == 240  # the config's max_time at its 1 s decisions
            for topic, n in counts.items():  # one per ship per step (plus the reset row)
                assert n == (1 if topic == "/map" else steps + 1), topic
            schemas = {s.name for s in summary.schemas.values()}
            assert {"foxglove.SceneUpdate", "foxglove.GeoJSON",
                    "ilfas_msgs/msg/ShipState"} <= schemas
            names = {a.name for a in reader.iter_attachments()}
            assert {"config.toml", "case.toml", "fmu_hashes.json", "harbour.geojson"} <= names


def test_nodes_are_separate_processes_and_the_bus_carries_every_step(split_config, tmp_path):
    run_id = f"t{os.getpid()}a"
    port = free_port()
    counter = _Counter(run_id, free_port())
    sim, others = _nodes(split_config, run_id, port, counter, policies=("own", "neighbours"))
    try:
        out, err = sim.communicate(timeout=120)
        assert sim.returncode == 0, err
        pids = {sim.pid, *(p.pid for p in others.values())}
        assert len(pids) == 4 and os.getpid() not in pids
        ep = read_episode(next((tmp_path / "rec").glob(f"{run_id}/*.mcap")))
        # the outside observer saw one observation message per decision step on zenoh
        assert counter.steps == ep.steps == 240
        assert {"reset", "step"} <= counter.kinds
        for p in others.values():  # the nodes leave on the simulator's shutdown record
            assert p.wait(timeout=20) == 0
    finally:
        counter.close()
        _stop([sim, *others.values()])


class _Rogue(_Counter):
    """An outsider on an open (credential-less) bus answering every step before the policy
    can: actions for a ship that does not exist, orders out of range, wrong shapes, for an
    episode not in the round, an answer that leaves the round's episode out, garbage."""

    def __init__(self, run_id, port):
        super().__init__(run_id, port)
        self.pub = self.session.declare_publisher(f"ilfas/{run_id}/policy/all/act")

    def _on(self, sample):
        header, _ = decode(sample.payload.to_bytes())
        if header["kind"] != "step":
            return
        at = {"run": header["run"], "kind": "act", "name": "all",
              "round": header["round"], "episodes": header["episodes"]}
        ep = np.array(header["episodes"])
        for arrays in ({"episodes": ep, "ships": np.array([99]), "actions": np.array([[0, 0]])},
                       {"episodes": ep, "ships": np.array([0]), "actions": np.array([[7, -1]])},
                       {"episodes": np.array([ep[0], ep[0]]), "ships": np.array([0, 1]),
                        "actions": np.array([0, 0])},
                       {"episodes": ep + 1, "ships": np.array([0]),
                        "actions": np.array([[0, 0]])}):
            self.pub.put(encode(at, arrays))
        self.pub.put(encode({**at, "episodes": []}, {"episodes": ep, "ships": np.array([0]),
                                                      "actions": np.array([[0, 0]])}))
        self.pub.put(b"not a message")
        self.pub.put(encode({**at, "round": "x"}))


def test_answers_for_ships_or_orders_that_do_not_exist_are_dropped_and_counted(config,
                                                                              tmp_path):
    run_id = f"t{os.getpid()}r"
    port = free_port()
    rogue = _Rogue(run_id, free_port())
    sim, others = _nodes(config, run_id, port, rogue)
    try:
        out, err = sim.communicate(timeout=120)
        assert sim.returncode == 0, err  # no IndexError: the episode sailed on
        end = [json.loads(x) for x in out.splitlines() if '"event": "end"' in x][-1]
        assert end["outcome"] == "timeout" and end["steps"] == 240
        assert end["dropped"] >= 6 * 200  # most steps' seven rogue answers (late ones: stale)
    finally:
        rogue.close()
        _stop([sim, *others.values()])


def _kill_mid_run(config, tmp_path, tag: str, node: str):
    """The nodes of an inward_2 run; once it is going, ``node`` killed with SIGKILL. The
    sim must exit 3 (a node failed); returns its recording of the episode."""
    run_id = f"t{os.getpid()}{tag}"
    port = free_port()
    counter = _Counter(run_id, free_port())
    sim, others = _nodes(config, run_id, port, counter, extra_sim=("--timeout", "5"))
    try:
        assert counter.event.wait(60), "the run did not get going"
        others[node].send_signal(signal.SIGKILL)
        out, err = sim.communicate(timeout=60)
        assert sim.returncode == 3, err
        files = list((tmp_path / "rec").glob(f"{run_id}/*.mcap"))
        assert len(files) == 1
        return read_episode(files[0])
    finally:
        counter.close()
        _stop([sim, *others.values()])


def test_killing_the_policy_ends_the_episode_with_policy_lost(config, tmp_path):
    ep = _kill_mid_run(config, tmp_path, "b", "all")
    assert ep.complete and ep.summary["outcome"] == "policy_lost"
    # finalised, and every step before the fault is in it
    assert 45 <= ep.steps < 240
    assert len(ep.per_ship["state"]["inbound_ferry_1"]) == ep.steps + 1
    assert np.isfinite(ep.states()).all()


def test_killing_the_orchestrator_ends_the_episode_with_orchestrator_lost(config, tmp_path):
    ep = _kill_mid_run(config, tmp_path, "o", "orchestrator")
    assert ep.complete and ep.summary["outcome"] == "orchestrator_lost"
    assert 45 <= ep.steps < 240
    assert len(ep.per_ship["state"]["own"]) == ep.steps + 1  # every step before it
    with open(ep.path, "rb") as fh:  # and the official reader reads it whole
        assert make_reader(fh).get_summary() is not None


def test_a_simulator_killed_mid_episode_leaves_a_readable_recording(config, tmp_path):
    run_id = f"t{os.getpid()}c"
    port = free_port()
    counter = _Counter(run_id, free_port())
    sim, others = _nodes(config, run_id, port, counter)
    try:
        assert counter.event.wait(60)
        sim.send_signal(signal.SIGKILL)
        sim.wait(timeout=10)
        time.sleep(2.0)  # the writer process sees the pipe close and finishes the file
        ep = read_episode(next((tmp_path / "rec").glob(f"{run_id}/*.mcap")))
        assert not ep.complete  # no end record ...
        assert ep.steps >= 40  # ... but every step written before the crash
        assert np.isfinite(ep.states()).all()
    finally:
        counter.close()
        _stop([sim, *others.values()])


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as fh:  # a zombie (not reaped yet) has stopped
        return fh.read().rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads /proc")
def test_run_killed_with_minus_9_takes_its_nodes_with_it(config, tmp_path):
    run = subprocess.Popen([sys.executable, "-m", "ilfas_cosim", "run", "--case", "inward_2",
                            "--config", str(config), "--policy", "scripted", "--episodes",
                            "3"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        first = run.stdout.readline()
        pids = [int(p) for p in re.search(r"pids ([\d, ]+)\)", first).group(1).split(", ")]
        deadline = time.monotonic() + 60  # the episode under way: its recording begun
        while not list((tmp_path / "rec").glob("*/inward_2-ep0000.mcap")):
            assert time.monotonic() < deadline, "the run did not get going"
            time.sleep(0.2)
        run.send_signal(signal.SIGKILL)
        run.wait(timeout=10)
        killed = time.monotonic()
        while any(_alive(p) for p in pids) and time.monotonic() - killed < 10:
            time.sleep(0.1)
        # every node gone (they watch every 0.2 s; the 2 s target is measured, not timed here)
        assert not [p for p in pids if _alive(p)], "nodes outlived run"
    finally:
        run.kill()
        run.wait()


def test_a_simulator_killed_under_run_is_one_line_saying_so(config, tmp_path):
    run = subprocess.Popen([sys.executable, "-m", "ilfas_cosim", "run", "--case", "inward_2",
                            "--config", str(config), "--policy", "scripted", "--episodes",
                            "30"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = run.stdout.readline()
        sim = int(re.search(r"pids (\d+)", first).group(1))
        deadline = time.monotonic() + 60
        while not list((tmp_path / "rec").glob("*/inward_2-ep0000.mcap")):
            assert time.monotonic() < deadline, "the run did not get going"
            time.sleep(0.2)
        os.kill(sim, signal.SIGKILL)  # 30 episodes: it is still sailing
        out, err = run.communicate(timeout=60)
    finally:
        run.kill()
        run.wait()
    assert run.returncode == 3
    lines = [ln for ln in err.splitlines() if ln.strip() and "\r" not in ln]
    assert any("error: node sim failed: killed by SIGKILL" in ln for ln in lines), err
    assert "resource_tracker" not in err and "Traceback" not in err
    ep = read_episode(next((tmp_path / "rec").glob("*/inward_2-ep0000.mcap")))
    assert ep.steps > 0  # what the writer had is readable


def _listen(endpoint: str, key: str, seconds: float, auth: str | None) -> int:
    """Messages on ``key`` seen in ``seconds`` by a session connected to ``endpoint``, which
    meanwhile publishes garbage as the run's policy."""
    from ilfas_cosim.bus.session import AUTH_ENV

    env = {**os.environ, AUTH_ENV: auth or ""}
    code = ("import sys, time, threading\n"
            "from ilfas_cosim.bus.session import open_session\n"
            "s = open_session([], [sys.argv[1]])\n"
            "n = [0]\n"
            "sub = s.declare_subscriber(sys.argv[2], lambda x: n.__setitem__(0, n[0] + 1))\n"
            "pub = s.declare_publisher(sys.argv[2].replace('sim/**', 'policy/all/act'))\n"
            "end = time.monotonic() + float(sys.argv[3])\n"
            "while time.monotonic() < end:\n"
            "    pub.put(b'garbage')\n"
            "    time.sleep(0.05)\n"
            "s.close()\n"
            "print(n[0])\n")
    out = subprocess.run([sys.executable, "-c", code, endpoint, key, str(seconds)], env=env,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return int(out.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads /proc")
def test_a_process_without_the_runs_credentials_can_neither_read_nor_publish(config):
    run = subprocess.Popen([sys.executable, "-m", "ilfas_cosim", "run", "--case", "inward_2",
                            "--config", str(config), "--policy", "scripted", "--episodes",
                            "12", "--no-record"], stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    try:
        first = run.stdout.readline()
        run_id = first.split()[1].rstrip(":")
        endpoint = re.search(r"bus (tcp/127\.0\.0\.1:\d+)", first).group(1)
        sim_pid = int(re.search(r"pids (\d+)", first).group(1))
        with open(f"/proc/{sim_pid}/environ", "rb") as fh:  # this user may: the same user
            env = dict(v.split(b"=", 1) for v in fh.read().split(b"\0") if b"=" in v)
        auth = env[b"ILFAS_BUS_AUTH"].decode()
        assert os.stat(auth).st_mode & 0o077 == 0 and auth not in " ".join(
            open(f"/proc/{sim_pid}/cmdline").read().split("\0"))
        key = f"ilfas/{run_id}/sim/**"  # the simulator's observations
        assert _listen(endpoint, key, 3.0, None) == 0  # no credentials: nothing at all
        assert _listen(endpoint, key, 3.0, auth) > 10  # the run's own: its traffic
        out, err = run.communicate(timeout=120)
        assert run.returncode == 0, err
        # every episode sailed to its end: the garbage published did not disturb it
        assert out.count("episode ") == 12 and out.count("timeout") == 12
    finally:
        run.kill()
        run.wait()


def test_a_recording_cut_mid_file_is_recovered_for_the_official_reader(recording, tmp_path,
                                                                      capsys):
    data = recording.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:len(data) * 2 // 3])  # power lost two thirds of the way
    with open(cut, "rb") as fh:
        try:
            seen = sum(1 for _ in make_reader(fh).iter_messages())
        except Exception:  # noqa: BLE001 - no summary, a torn chunk: it may give up
            seen = 0
    whole = tmp_path / "whole.mcap"
    assert main(["replay", str(cut), "--recover", str(whole)]) == 0
    out = capsys.readouterr().out
    assert "cut: read to its last complete record" in out
    assert cut.read_bytes() == data[:len(data) * 2 // 3]  # the original is left alone
    from mcap.reader import SeekingReader

    with open(whole, "rb") as fh:
        reader = SeekingReader(fh, validate_crcs=True)
        summary = reader.get_summary()
        n = sum(1 for _ in reader.iter_messages())
    assert summary is not None and n == summary.statistics.message_count > seen
    ep, full = read_episode(whole), read_episode(recording)
    assert 100 < ep.steps < full.steps
    np.testing.assert_array_equal(ep.states(), full.states()[:ep.steps + 1])
    assert set(ep.attachments) == set(full.attachments)
    # bad input is one line: the same path twice, or a file with nothing to recover
    assert main(["replay", str(cut), "--recover", str(cut)]) == 2
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(data[:8])
    assert main(["replay", str(junk), "--recover", str(tmp_path / "x.mcap")]) == 2
    err = capsys.readouterr().err
    assert err.count("error:") == 2 and "no complete record" in err


def _rewritten(recording, out, change):
    """A copy of ``recording`` with ``change(record)`` applied to each of its records."""
    from ilfas_cosim.recording.mcap_file import McapFile
    from ilfas_cosim.recording.recover import copy_records, read_cut

    cut = read_cut(recording)
    cut.records = [change(r) for r in cut.records]
    f = McapFile(out, profile=cut.profile)
    copy_records(cut, f)
    f.close()
    return out


@pytest.mark.parametrize("what, words", [
    ("episode_json", "episode.json attachment is not a JSON object"),
    ("empty_episode_json", "episode.json attachment is not a JSON object"),
    ("garbage_cdr", "does not decode as its topic's schema"),
])
def test_a_damaged_recording_is_one_line_from_replay(recording, tmp_path, capsys, what,
                                                     words):
    from dataclasses import replace

    from mcap.records import Attachment, Message

    state_channels = set()

    def change(r):
        if isinstance(r, Attachment) and r.name == "episode.json" and "json" in what:
            return replace(r, data=b"" if what.startswith("empty") else b"{not json")
        if what == "garbage_cdr" and isinstance(r, Message) and r.channel_id in state_channels:
            return replace(r, data=b"\x00\x01\x00\x00garbage")
        if hasattr(r, "topic") and r.topic == "/ships/own/state":
            state_channels.add(r.id)
        return r

    bad = _rewritten(recording, tmp_path / "bad.mcap", change)
    assert main(["replay", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and words in err


def test_a_corrupt_chunk_reads_to_the_record_before_it(recording, tmp_path, capsys):
    data = bytearray(recording.read_bytes())
    with open(recording, "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    chunk = chunks[len(chunks) // 2]
    middle = chunk.chunk_start_offset + chunk.chunk_length // 2
    data[middle:middle + 16] = bytes(16)  # a torn sector inside a chunk's compressed data
    bad = tmp_path / "torn.mcap"
    bad.write_bytes(bytes(data))
    assert main(["replay", str(bad)]) == 0
    ep = read_episode(bad)
    assert not ep.complete and 10 < ep.steps < read_episode(recording).steps


def test_replay_info_prints_the_summary_the_mcap_cli_would(recording, capsys):
    assert main(["replay", str(recording), "--info"]) == 0
    out = capsys.readouterr().out
    for words in ("library: ilfas-cosim", "profile: ilfas", "messages: ", "duration: ",
                  "compression:", "\tzstd: [", "channels:", "attachments: 7", "metadata: 1",
                  "/ships/own/location", "foxglove.LocationFix [protobuf] [protobuf]",
                  "ilfas_msgs/msg/ShipState [ros2msg] [cdr]"):
        assert words in out, words
    with open(recording, "rb") as fh:
        count = make_reader(fh).get_summary().statistics.message_count
    assert f"messages: {count}" in out


def test_replay_verifies_and_renders_a_fresh_recording(recording, tmp_path, capsys):
    f = recording
    gif, png = tmp_path / "ep.gif", tmp_path / "ep.png"
    assert main(["replay", str(f), "--verify", "--render", str(gif)]) == 0
    out = capsys.readouterr().out
    assert "verified: all 240 steps of 3 ships equal bit for bit" in out
    assert "outcome timeout" in out and "inbound_ferry_1" in out
    from PIL import Image

    with Image.open(gif) as im:  # 100 frames of 240 steps, none alike (the ships move)
        assert im.format == "GIF" and im.n_frames == 100 and im.size == (432, 432)
    assert main(["replay", str(f), "--render", str(png)]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
    mp4 = tmp_path / "ep.mp4"  # ffmpeg from imageio-ffmpeg (the test extras)
    assert main(["replay", str(f), "--render", str(mp4)]) == 0
    assert mp4.read_bytes()[4:8] == b"ftyp" and mp4.stat().st_size > 10_000


def test_replay_counts_the_control_actions_the_run_counted(tmp_path, capsys):
    # the shipped Sailing asks for "speed up" at full speed: not a changed order, not counted
    config = tmp_path / "config.toml"  # its decision period; she arrives, the others sail on
    config.write_text(f'[simulation]\nmax_time = 900.0\n[recording]\ndir = "{tmp_path / "rec"}"\n')
    assert main(["run", "--case", "inward_2", "--config", str(config)]) == 0
    ran = re.search(r"actions (\d+) speed / (\d+) steering", capsys.readouterr().out)
    f = next((tmp_path / "rec").glob("*/inward_2-ep0000.mcap"))
    asked = (read_episode(f).actions()[1:, 0, 0] != 1).sum()
    assert main(["replay", str(f)]) == 0
    out = capsys.readouterr().out
    own = next(ln for ln in out.splitlines() if ln.strip().startswith("own"))
    assert ran and f"actions {ran[1]} speed / {ran[2]} steering" in own
    assert "None" not in out and "under way" in out  # the neighbours sail on past her end
    assert asked > int(ran[1])  # the case it is about: more asked than changed


def test_replay_verify_detects_a_tampered_recording(recording):
    from ilfas_cosim.recording.reader import read_episode as read
    from ilfas_cosim.replay import verify

    ep = read(recording)
    st = ep.per_ship["state"]["inbound_ferry_1"].copy()
    st["north"][120] += 1e-9
    ep.per_ship["state"]["inbound_ferry_1"] = st
    ok, report = verify(ep)
    assert not ok and "step 120" in report


# --------------------------------------------------------------------------- bad input


def test_unknown_case_lists_the_known_ones(capsys):
    assert main(["run", "--case", "inward_9"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: no case named 'inward_9'") and "inward_2" in err


def test_bad_config_is_one_line(tmp_path, capsys):
    bad = tmp_path / "c.toml"
    bad.write_text("[simulation]\nstep = -1\n")
    assert main(["run", "--case", "inward_2", "--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "step > 0" in err


def test_an_unknown_policy_layout_is_one_line(tmp_path, capsys):
    bad = tmp_path / "c.toml"
    bad.write_text('[bus]\npolicies = ["own"]\n')
    assert main(["run", "--case", "inward_2", "--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "[bus] policies" in err and '["all"]' in err


def test_a_port_already_taken_is_one_clear_line(tmp_path, capsys):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        cfg = tmp_path / "c.toml"
        cfg.write_text(f'[bus]\nlisten = ["tcp/127.0.0.1:{port}"]\n[recording]\n'
                       f'dir = "{tmp_path / "rec"}"\n')
        assert main(["run", "--case", "inward_2", "--config", str(cfg),
                     "--policy", "scripted"]) == 3
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and "already in use" in lines[0] and str(port) in lines[0]


def test_replay_of_bad_files_is_one_line(tmp_path, capsys, recording, monkeypatch):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    assert main(["replay", str(junk)]) == 2
    assert "is not an MCAP file" in capsys.readouterr().err
    assert main(["replay", str(tmp_path / "missing.mcap")]) == 2
    assert "does not exist" in capsys.readouterr().err
    # a truncated recording still replays what it holds
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(recording.read_bytes()[:60_000])
    capsys.readouterr()
    assert main(["replay", str(cut)]) == 0
    assert "incomplete" in capsys.readouterr().out
    # an MCAP file that is not ours
    other = tmp_path / "other.mcap"
    from mcap.writer import Writer

    with open(other, "wb") as fh:
        w = Writer(fh)
        w.start()
        w.finish()
    assert main(["replay", str(other)]) == 2
    assert "not an ilfas-cosim episode recording" in capsys.readouterr().err
    # drawings: a name we cannot draw, a missing folder, mp4 without ffmpeg
    monkeypatch.setattr("ilfas_cosim.replay._ffmpeg", lambda: None)
    for out, said in (("ep.svg", "use a .gif, .mp4 or .png"), ("no/ep.gif", "does not exist"),
                      ("ep.mp4", "needs ffmpeg on the PATH")):
        assert main(["replay", str(recording), "--render", str(tmp_path / out)]) == 2
        err = capsys.readouterr().err
        assert said in err and len(err.strip().splitlines()) == 1
        assert not (tmp_path / out).exists()
    assert zenoh  # the bus library is importable where the tests run



def test_a_case_file_given_as_a_path_runs_and_its_collision_says_how(tmp_path, config, capsys,
                                                                    rear_end_case):
    """A case outside the project's cases/ folder: the orchestrator and policy nodes set up
    each episode from the case text the simulator sends. The own ship, holding its speed,
    runs into the tug's stern: the run, the recording and its replay name the encounter."""
    case = rear_end_case
    assert main(["run", "--case", str(case), "--config", str(config), "--policy", "keep"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"episode 0: collision .* with slow_tug_1 \(overtaking, 3\.\d against "
                     r"1\.\d m/s\)", out), out
    f = next((tmp_path / "rec").glob("*-rear_end-*/rear_end-ep0000.mcap"))  # named by file
    ep = read_episode(f)
    assert ep.summary["outcome"] == "collision"
    assert ep.summary["contact"]["with"] == "slow_tug_1"
    assert ep.summary["contact"]["encounter"] == "overtaking"
    assert ep.summary["contact"]["speed"] > ep.summary["contact"]["other_speed"] + 1.5
    assert main(["replay", str(f), "--verify"]) == 0
    out = capsys.readouterr().out
    assert "outcome collision, with slow_tug_1 (overtaking" in out and "verified" in out


def _tide_config_misspelt(folder):
    path = folder / "tide.toml"
    path.write_text(_short_config(folder).read_text()
                    + '[environment]\nfmu = "plugins/tide.fmu"\n'
                      '[environment.parameters]\namplitud = 1.0\n')
    return path


def test_a_bad_environment_fmu_setting_fails_before_any_node_starts(tmp_path, capsys):
    cfg = _tide_config_misspelt(tmp_path)
    assert main(["run", "--case", "inward_2", "--config", str(cfg), "--policy", "scripted"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "has no parameter 'amplitud'" in err[0] and "amplitude" in err[0]
    assert not (tmp_path / "rec").exists()  # no run folder, no node started
    # the simulator node alone says so too and exits, its bus session closed (it hung)
    proc = subprocess.run([sys.executable, "-m", "ilfas_cosim", "sim", "--config", str(cfg),
                           "--run-id", "bad-env", "--case", "inward_2", "--listen",
                           f"tcp/127.0.0.1:{free_port()}"], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2 and "has no parameter 'amplitud'" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_sigterm_stops_a_run_its_nodes_and_closes_the_recording_in_progress(tmp_path):
    """As ``timeout`` or ``kill`` would, on a run started with SIGINT ignored (``&`` in a
    script): the nodes inherit that, so the stop must not rely on SIGINT reaching them."""
    import queue

    cfg = _short_config(tmp_path)
    ignored = signal.signal(signal.SIGINT, signal.SIG_IGN)  # inherited through exec
    try:
        proc = subprocess.Popen([sys.executable, "-m", "ilfas_cosim", "run", "--case",
                                 "inward_2", "--config", str(cfg), "--policy", "scripted",
                                 "--episodes", "50"], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
    finally:
        signal.signal(signal.SIGINT, ignored)
    lines: queue.Queue = queue.Queue()
    reader = threading.Thread(target=lambda: [lines.put(ln) for ln in proc.stdout], daemon=True)
    reader.start()
    try:
        first = lines.get(timeout=120)  # run ...: ... 3 processes (pids a, b, c)
        pids = [int(p) for p in re.search(r"pids ([\d, ]+)\)", first).group(1).split(",")]
        assert len(pids) == 3 and lines.get(timeout=120).startswith("episode 0: ")
        second = None
        for _ in range(600):  # bounded: until the second episode's file has steps in it
            files = sorted((tmp_path / "rec").glob("*/inward_2-ep0001.mcap"))
            if files and files[0].stat().st_size > 40_000:
                second = files[0]
                break
            time.sleep(0.1)
        assert second is not None, "the second episode did not start"
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=90)
    finally:
        _stop([proc])
    reader.join(timeout=10)  # the rest of the output, to the pipe's end
    err, out = proc.stderr.read(), "".join(lines.queue)
    assert proc.returncode == 143, err
    assert "stopping the nodes" in out and "Traceback" not in err
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    files = sorted((tmp_path / "rec").glob("*/inward_2-ep*.mcap"))
    assert 2 <= len(files) < 50
    last = read_episode(files[-1])
    assert last.steps >= 1 and np.isfinite(last.states()).all()
    sim_log = next((tmp_path / "rec").glob("*/logs/sim.log")).read_text()
    assert "Traceback" not in sim_log  # the recorder's writer was not cut mid-step


def test_a_recording_cut_before_its_first_step_is_one_line(recording, tmp_path, capsys):
    data, cut = recording.read_bytes(), tmp_path / "cut.mcap"
    for size in range(5_000, len(data), 1_000):  # past the attachments, short of a state
        cut.write_bytes(data[:size])
        try:
            if len(read_episode(cut).states()) == 0:
                break
        except Exception:  # noqa: BLE001 - not far enough in for an episode yet
            continue
    else:
        pytest.fail("no cut of the recording holds its attachments but no state")
    assert main(["replay", str(cut)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds no ship state" in err[0]
