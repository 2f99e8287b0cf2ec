"""``run --parallel N``: several episodes in flight on one simulator, in rounds that carry
all of them, with the recordings a run of one episode at a time writes."""

import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from ilfas_cosim.cli import main
from ilfas_cosim.recording.reader import read_episode


def _config(folder, name, max_time=90.0):
    path = folder / f"{name}.toml"
    path.write_text(f'[simulation]\ndecision_period = 1.0\nmax_time = {max_time}\n'
                    f'[recording]\ndir = "{folder / name}"\n')
    return path


def _episodes(folder):
    return {p.name: read_episode(p) for p in sorted(folder.glob("*/*-ep*.mcap"))}


CASE = "validation/harbour_inbound"  # speeds drawn per seed: no two episodes alike


def test_episodes_in_flight_record_what_one_at_a_time_records(tmp_path, capsys):
    one, three = _config(tmp_path, "one"), _config(tmp_path, "three")
    assert main(["run", "--case", CASE, "--episodes", "4", "--seed", "5",
                 "--config", str(one), "--policy", "scripted"]) == 0
    assert main(["run", "--case", CASE, "--episodes", "4", "--seed", "5",
                 "--parallel", "3", "--config", str(three), "--policy", "scripted"]) == 0
    out = capsys.readouterr().out
    assert "4 episode(s), 3 in flight" in out
    assert all(f"episode {k}:" in out for k in range(4))
    alone, together = _episodes(tmp_path / "one"), _episodes(tmp_path / "three")
    assert sorted(together) == [f"harbour_inbound-ep{k:04d}.mcap" for k in range(4)]
    for name, a in alone.items():
        b = together[name]
        assert b.complete and a.summary["outcome"] == b.summary["outcome"]
        assert a.steps == b.steps == 90
        np.testing.assert_array_equal(a.states(), b.states())  # bit for bit
        for ship in a.ships:
            np.testing.assert_array_equal(a.observations[ship], b.observations[ship])
        assert a.events == b.events
    # the episodes differ from each other (their seeds do), so the equality means something
    states = [e.states() for e in together.values()]
    assert not np.array_equal(states[0], states[1])
    # and each re-simulates in one process, bit for bit
    assert main(["replay", str(next(iter((tmp_path / "three").glob("*/*-ep0002.mcap")))),
                 "--verify"]) == 0
    assert "equal bit for bit" in capsys.readouterr().out


def test_a_policy_killed_with_episodes_in_flight_ends_them_all(tmp_path):
    cfg = _config(tmp_path, "kill", max_time=600.0)
    run = subprocess.Popen([sys.executable, "-m", "ilfas_cosim", "run", "--case", "inward_2",
                            "--episodes", "6", "--parallel", "3", "--config", str(cfg),
                            "--policy", "scripted"], stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    try:
        logs = tmp_path / "kill"
        deadline = time.monotonic() + 90
        while not list(logs.glob("*/inward_2-ep0002.mcap")) and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(1.0)  # the three episodes in flight are under way
        pids = subprocess.run(["pgrep", "-f", f"policy --run-id .*--config {cfg}"],
                              capture_output=True, text=True).stdout.split()
        assert pids, "the policy node was not found"
        for pid in pids:
            subprocess.run(["kill", "-KILL", pid])
        out, err = run.communicate(timeout=90)
    finally:
        if run.poll() is None:
            run.send_signal(signal.SIGKILL)
    assert run.returncode == 3
    lost = [line for line in out.splitlines() if "policy_lost" in line]
    assert len(lost) == 3, out  # every episode in flight, and no new one started
    files = sorted((tmp_path / "kill").glob("*/inward_2-ep*.mcap"))
    assert [f.name for f in files] == [f"inward_2-ep{k:04d}.mcap" for k in range(3)]
    for f in files:
        ep = read_episode(f)
        assert ep.complete and ep.summary["outcome"] == "policy_lost" and ep.steps > 0
    assert "error:" in err


@pytest.mark.parametrize("args, words", [
    (["--parallel", "0"], "--parallel must be >= 1, got 0"),
    (["--parallel", "2", "--live"], "--live serves one episode at a time"),
    (["--parallel", "1000"], "at most 256 episodes in flight"),
])
def test_bad_parallel_settings_are_one_line(tmp_path, capsys, args, words):
    cfg = _config(tmp_path, "bad")
    assert main(["run", "--case", "inward_2", "--config", str(cfg), "--policy", "scripted",
                 *args]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0]
    assert not (tmp_path / "bad").exists()  # nothing started, nothing written
