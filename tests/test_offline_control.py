"""Offline retraining of the Control layer from MCAP recordings (issue 7)."""

import json
import shutil

import numpy as np
import pytest
import torch
from mcap.writer import Writer

from ilfas_cosim.cli import main
from ilfas_cosim.models import checkpoint
from ilfas_cosim.recording.reader import read_episode
from ilfas_cosim.rl.control import SHIPPED_CONTROL, Actuation, load_control, tracking_reward
from ilfas_cosim.rl.model_based import Scale, commands_of, control_features
from ilfas_cosim.rl.transitions import find_recordings, load_dataset

# one worker runs this file, so its costly module fixture is made once (pytest-xdist)
pytestmark = pytest.mark.xdist_group("offline_logs")


def _config(tmp_path, name, plugin, period=1.0, max_time=500.0):
    path = tmp_path / f"{name}.toml"
    path.write_text(f'[simulation]\ndecision_period = {period}\nmax_time = {max_time}\n'
                    f'[environment]\nfmu = "plugins/{plugin}.fmu"\n'
                    f'[recording]\ndir = "{tmp_path / "rec" / name}"\n')
    return path


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """Episodes recorded with ``run`` under the PID autopilot, in calm water and wind."""
    tmp = tmp_path_factory.mktemp("logs")
    for name, plugin, case, seed in (("calm", "calm", "inward_2", 0),
                                     ("wind", "wind", "inward_2", 1),
                                     ("wind2", "wind", "outward_4", 2),
                                     ("calm2", "calm", "complex_8", 3)):
        assert main(["run", "--case", case, "--policy", "scripted", "--seed", str(seed),
                     "--config", str(_config(tmp, name, plugin, max_time=1200.0))]) == 0
    return tmp / "rec"


def test_a_transition_is_one_recorded_step_of_one_ship(logs):
    path = sorted(logs.glob("calm/*/*.mcap"))[0]
    ep = read_episode(path)
    data = load_dataset([path])
    a = data.arrays
    info = ep.info
    assert info["control"] == {"kind": "pid", "name": "PID autopilot"}
    assert {v["name"] for v in info["vessels"]} == {v.name for v in data.vessels}
    own = ep.per_ship
    sa, co, st = (own[k]["own"] for k in ("sailing_action", "control", "state"))
    k = 40  # step 40 -> 41 of the own ship (ship 0: its rows come first)
    assert a["state"][k, 2] == pytest.approx(st["heading"][k], abs=1e-6)
    assert a["next_state"][k, 3] == pytest.approx(st["u"][k + 1], abs=1e-6)
    assert a["target"][k, 1] == pytest.approx(sa["target_heading"][k + 1], abs=1e-6)
    assert a["command"][k, 0] == pytest.approx(co["rudder_cmd"][k + 1], abs=1e-6)
    assert a["environment"][k, 2] == pytest.approx(ep.environment["wind_speed"][k])
    # every sailing step of every ship is there, and nothing else
    n = sum(int(((ep.per_ship["reward"][s]["active"][:-1] > 0)
                 & (ep.per_ship["control"][s]["mooring"][1:] <= 0)).sum()) for s in ep.ships)
    assert len(data) == n == data.sources[0].transitions
    assert data.step_period == 1.0
    # Formula 5 from the logged step: the target against the state reached
    dh = np.angle(np.exp(1j * (a["target"][k, 1] - a["next_state"][k, 2])))
    v = data.vessels[a["vessel"][k]]
    assert tracking_reward(dh, a["target"][k, 0] - a["next_state"][k, 3], v.heading_step,
                           v.speed_step) <= 0.0


def test_a_large_set_streams_through_a_bounded_uniform_sample(logs):
    paths, missing = find_recordings([str(logs), str(logs / "**" / "*.mcap")])
    assert not missing and len(paths) == 4  # a folder and a glob, no repeats
    full = load_dataset(paths)
    small = load_dataset(paths, limit=500)
    assert len(small) == 500 and small.seen == len(full)
    # the sample reaches into every file, not only the first
    assert set(np.unique(small.arrays["episode"])) == {0, 1, 2, 3}


def test_the_torch_twin_of_controls_features_and_commands_is_exact(logs):
    data = load_dataset(sorted(logs.glob("wind/*/*.mcap")))
    a = data.arrays
    rows = np.arange(0, len(data), 97)
    act = Actuation(data.vessels).take(a["vessel"][rows])
    heading_step = np.array([v.heading_step for v in data.vessels])
    sc = Scale(Actuation(data.vessels), heading_step).take(torch.as_tensor(a["vessel"][rows]))
    st, tg, env = (a[k][rows].astype(np.float64) for k in ("state", "target", "environment"))
    ref = act.observe(st, tg, env)
    got = control_features(*(torch.as_tensor(x, dtype=torch.float32) for x in (st, tg, env)),
                           sc)
    np.testing.assert_allclose(got.numpy(), ref, atol=1e-5)
    action = np.random.default_rng(0).uniform(-1.2, 1.2, (len(rows), 2))
    cmd = np.zeros((len(rows), 2))
    act.command(action, tg[:, 0], cmd)
    got = commands_of(torch.as_tensor(action, dtype=torch.float32),
                      torch.as_tensor(tg[:, 0], dtype=torch.float32), sc)
    np.testing.assert_allclose(got.numpy(), cmd, rtol=1e-5, atol=1e-5)
    # the inverse, where neither the action nor the propeller's range clipped it
    inside = (np.abs(action).max(1) < 1.0) & (cmd[:, 1] > act.prop_min) & \
        (cmd[:, 1] < act.prop_max)
    assert inside.sum() > 10
    np.testing.assert_allclose(act.action_of(cmd, tg[:, 0])[inside], action[inside], atol=1e-5)


def test_retrain_from_run_logs_then_eval_in_an_unseen_plugin(logs, tmp_path, capsys):
    out = tmp_path / "offline"
    assert main(["control", "retrain", str(logs), "--out", str(out), "--steps", "300",
                 "--model-steps", "1500", "--horizon", "20", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "transitions of 4 episode(s)" in text and "held-out episodes" in text
    data = torch.load(out / "control.pt", weights_only=True)  # weights and plain data only
    prov = data["provenance"]
    assert data["control_period"] == 1.0 and data["method"] == "offline model-based"
    assert {f["sha256"] for f in prov["files"]} and all(len(f["sha256"]) == 64
                                                        for f in prov["files"])
    assert prov["environments"] == ["calm.fmu", "wind.fmu"]
    assert prov["controls"] == [{"kind": "pid", "name": "PID autopilot"}]
    # the hull model learnt the dynamics: 1 is no better than the mean change
    assert data["figures"]["model_val_error"] < 0.9
    report = tmp_path / "eval.json"
    assert main(["control", "eval", "--control", str(out / "control.pt"), "--environment",
                 "tide", "--seeds", "3", "--order-time", "120", "--episodes", "0",
                 "--json", str(report), "--quiet"]) == 0
    table = json.loads(report.read_text())
    assert table["environment"] == "tide.fmu"
    rows = table["controls"]
    retrained = rows[f"{out / 'control.pt'} (offline model-based)"]
    pid = rows["PID autopilot (logging Control)"]  # the Control that produced the logs
    # the retrained Control follows the orders at least as well as the PID that logged
    # (within the noise of a budget this small), and the heading step about as well
    assert retrained["orders"]["heading_rms_deg"] <= 1.05 * pid["orders"]["heading_rms_deg"]
    assert retrained["heading_step"]["heading_rms_deg"] <= \
        1.1 * pid["heading_step"]["heading_rms_deg"]


def test_run_records_which_learned_control_drove_the_ships(tmp_path, logs):
    out = tmp_path / "c.pt"
    assert main(["control", "retrain", str(logs / "calm"), "--out", str(out), "--steps", "2",
                 "--model-steps", "20", "--horizon", "2", "--quiet"]) == 0
    config = _config(tmp_path, "learned", "calm", max_time=30.0)
    assert main(["run", "--case", "route_only", "--policy", "scripted", "--control", str(out),
                 "--config", str(config)]) == 0
    ep = read_episode(sorted((tmp_path / "rec" / "learned").glob("*/*.mcap"))[0])
    ctl = ep.info["control"]
    assert ctl["kind"] == "learned" and ctl["path"] == str(out) and len(ctl["sha256"]) == 64


def _junk(folder, logs):
    """A text file, a truncated recording, an MCAP file that is not ours."""
    folder.mkdir()
    (folder / "notes.mcap").write_text("not a recording\n")
    good = sorted(logs.glob("calm/*/*.mcap"))[0]
    raw = good.read_bytes()
    (folder / "cut.mcap").write_bytes(raw[:len(raw) // 2])
    with open(folder / "foreign.mcap", "wb") as fh:
        w = Writer(fh)
        w.start()
        sid = w.register_schema("x", "jsonschema", b"{}")
        cid = w.register_channel("/chatter", "json", sid)
        w.add_message(cid, 0, b"{}", 0)
        w.finish()
    return good


def _without_control(src, dst):
    """A copy of a recording whose /ships/<id>/control topics were never written."""
    from mcap.reader import make_reader

    with open(src, "rb") as fh, open(dst, "wb") as out:
        reader = make_reader(fh)
        w = Writer(out)
        w.start()
        for a in reader.iter_attachments():
            w.add_attachment(a.log_time, a.create_time, a.name, a.media_type, a.data)
        for m in reader.iter_metadata():
            w.add_metadata(m.name, m.metadata)
        ids = {}
        for schema, channel, message in reader.iter_messages():
            if channel.topic.endswith("/control"):
                continue
            if channel.id not in ids:
                sid = w.register_schema(schema.name, schema.encoding, schema.data)
                ids[channel.id] = w.register_channel(channel.topic, channel.message_encoding,
                                                     sid)
            w.add_message(ids[channel.id], message.log_time, message.data,
                          message.publish_time)
        w.finish()


def test_bad_files_are_one_line_each_and_the_rest_is_used(tmp_path, logs, capsys):
    folder = tmp_path / "mixed"
    good = _junk(folder, logs)
    shutil.copy(good, folder / "good.mcap")
    _without_control(good, folder / "no_control.mcap")
    out = tmp_path / "m.pt"
    assert main(["control", "retrain", str(folder), "--out", str(out), "--steps", "2",
                 "--model-steps", "20", "--horizon", "2", "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "skipped" in err and "notes.mcap" in err and "not an MCAP file" in err
    assert "foreign.mcap" in err and "not an ilfas-cosim episode recording" in err
    assert "no_control.mcap" in err and "no /ships/<id>/control topics" in err
    assert "Traceback" not in err
    files = {f["path"].rsplit("/", 1)[1]: f for f in
             torch.load(out, weights_only=True)["provenance"]["files"]}
    assert files["cut.mcap"]["transitions"] > 0 and not files["cut.mcap"]["complete"]
    assert files["good.mcap"]["transitions"] > files["cut.mcap"]["transitions"]


def test_nothing_usable_is_one_line_and_a_non_zero_exit(tmp_path, logs, capsys):
    folder = tmp_path / "junk"
    _junk(folder, logs)
    (folder / "cut.mcap").unlink()
    out = tmp_path / "none.pt"
    assert main(["control", "retrain", str(folder), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.strip().splitlines()[-1].startswith("error: no usable Control transitions")
    assert not out.exists()
    assert main(["control", "retrain", str(tmp_path / "nowhere" / "*.mcap"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("error: no recordings found") and "Traceback" not in "".join(err)


def test_a_control_of_another_rate_is_refused_by_run_in_one_line(tmp_path, logs, capsys):
    assert main(["run", "--case", "route_only", "--policy", "scripted", "--config",
                 str(_config(tmp_path, "slow", "calm", period=2.0, max_time=60.0))]) == 0
    out = tmp_path / "slow.pt"
    assert main(["control", "retrain", str(tmp_path / "rec" / "slow"), "--out", str(out),
                 "--steps", "2", "--model-steps", "20", "--horizon", "2", "--quiet"]) == 0
    assert checkpoint.load(out, fmt=checkpoint.CONTROL_FORMAT)["control_period"] == 2.0
    capsys.readouterr()
    config = _config(tmp_path, "odd", "calm", period=3.0, max_time=30.0)
    assert main(["run", "--case", "route_only", "--control", str(out), "--config",
                 str(config)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "does not divide" in err[0]


def test_eval_bad_input_is_one_line(tmp_path, logs, capsys):
    out = tmp_path / "e.pt"
    assert main(["control", "retrain", str(logs / "calm"), "--out", str(out), "--steps", "2",
                 "--model-steps", "20", "--horizon", "2", "--quiet"]) == 0
    capsys.readouterr()
    for argv, words in ((["--control", str(out), "--environment", "nope"], "no plug-in"),
                        (["--control", "ilfas_cosim/data/sailing.pt"], "not an ilfas-cosim "
                                                                       "Control checkpoint"),
                        (["--control", str(out), "--seeds", "0"], "--seeds must be")):
        assert main(["control", "eval", *argv, "--episodes", "0", "--quiet"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and words in err[0], err


def test_the_shipped_control_drives_every_ship(tmp_path, capsys):
    net, period = load_control("learned")
    assert period == 1.0 and net.squash
    record = json.loads((SHIPPED_CONTROL.parent / "control.json").read_text())
    assert record["method"] == "offline model-based" and record["provenance"]["files"]
    out = tmp_path / "eval.json"
    assert main(["eval", "--case", "route_only", "--policy", "scripted", "--episodes", "1",
                 "--control", "learned", "--json", str(out), "--quiet"]) == 0
    r = json.loads(out.read_text())
    assert r["control"] == "learned" and r["success"] == 1.0


def test_a_learned_control_inside_longer_decisions_runs_over_the_bus_and_replays(tmp_path,
                                                                                 capsys):
    """The Control acts every 1 s, Sailing and the case orchestrator every 3 s, over zenoh;
    the recording re-simulates bit for bit on the same Control."""
    config = _config(tmp_path, "bus3", "calm", period=3.0, max_time=150.0)
    assert main(["run", "--case", "inward_2", "--policy", "scripted", "--control", "learned",
                 "--config", str(config)]) == 0
    out = capsys.readouterr().out
    assert "episode 0: timeout" in out and "lost" not in out  # 50 decisions, all answered
    path = sorted((tmp_path / "rec" / "bus3").glob("*/*.mcap"))[0]
    ep = read_episode(path)
    assert ep.steps == 50 and ep.info["control"]["path"] == str(SHIPPED_CONTROL)
    assert main(["replay", str(path), "--verify"]) == 0
    assert "equal bit for bit" in capsys.readouterr().out
