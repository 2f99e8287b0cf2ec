"""The commands a user types."""

from ilfas_cosim.cli import main


def test_fmus_build_and_validate_succeed(capsys):
    assert main(["fmus", "build"]) == 0
    out = capsys.readouterr().out
    assert "hull_mmg" in out and "[6/6]" in out
    assert main(["fmus", "validate"]) == 0
    out = capsys.readouterr().out
    assert out.count(": valid") == 6


def test_bench_fmus_prints_its_figures(capsys):
    assert main(["bench", "fmus", "--quick"]) == 0
    out = capsys.readouterr().out
    for contender in ("ours", "ports", "fmpy", "libcosim"):
        assert contender in out
    assert "9 hull(s) + env" in out and "restore_state" in out


def test_unknown_benchmark_is_an_error(capsys):
    assert main(["bench", "nothing"]) == 2
    assert "unknown benchmark 'nothing'" in capsys.readouterr().err


def test_bench_decision_prints_steps_per_second_growth_and_profile(capsys):
    assert main(["bench", "decision", "--quick"]) == 0
    out = capsys.readouterr().out
    assert "decision steps/s" in out and "target >= 1,000" in out
    for n in (2, 4, 8, 16):
        assert f"| {n} |" in out
    assert "LiDAR (C)" in out and "AIS tracking" in out and "FMUs" in out
    # the physics floor, and the per-episode and vector paths against it
    assert "physics floor" in out and "x the floor; target <= 3" in out


def test_bench_training_counts_every_agent_of_whole_iterations():
    """With no exams every decision trains: one agent per env step alone, more with
    self-play (inward_2's two neighbours learn too)."""
    from ilfas_cosim.bench.training import SETUPS, measure

    result = measure(workers=(0, 1), rounds=1, rollout=48, num_envs=(1, 3))
    alone, self_play = SETUPS
    for w in (0, 1):
        for e in (1, 3):  # one episode per worker, or a vector env of three
            a, s = result[alone, w, e], result[self_play, w, e]
            assert a["env_steps_per_s"] > 0
            assert a["agent_steps_per_s"] == a["env_steps_per_s"]
            assert s["agent_steps_per_s"] > 1.5 * s["env_steps_per_s"]
            # the learner's update alone is a part of the iteration: its rate is the higher
            for r in (a, s):
                assert r["learner_ceiling"] > r["agent_steps_per_s"]


def test_bench_bus_counts_the_recording_writers_cpu_time(tmp_path):
    from ilfas_cosim.bench.bus import _in_process
    from ilfas_cosim.config import load_config

    cfg = tmp_path / "c.toml"
    cfg.write_text("[simulation]\nmax_time = 60.0\n")
    config = load_config(cfg)
    rate, plain = _in_process(config, False, tmp_path / "rec")
    rate_rec, recorded = _in_process(config, True, tmp_path / "rec")
    assert rate > 0 and rate_rec > 0 and plain > 0 and recorded > 0
    assert len(list((tmp_path / "rec").rglob("*.mcap"))) == 1  # only the recorded run wrote


def test_output_to_a_reader_that_went_away_is_no_traceback():
    """``ilfas-cosim cases list | head -1``: the reader closes the pipe; the command stops
    quietly with the shell's code for it (141), not a BrokenPipeError traceback."""
    import os
    import subprocess
    import sys

    read, write = os.pipe()
    os.close(read)  # gone before the first line is written
    proc = subprocess.run([sys.executable, "-m", "ilfas_cosim", "cases", "list"],
                          stdout=write, stderr=subprocess.PIPE, text=True, timeout=120)
    os.close(write)
    assert proc.returncode == 141
    assert "Traceback" not in proc.stderr and proc.stderr == ""


def test_control_pid_names_the_default_autopilot(capsys):
    assert main(["eval", "--case", "inward_2", "--policy", "scripted", "--control", "pid",
                 "--episodes", "1", "--workers", "0", "--quiet"]) == 0
    assert "inward_2" in capsys.readouterr().out


def test_bench_suites_times_the_encounter_suite_and_the_judge(capsys):
    assert main(["bench", "suites", "--quick"]) == 0
    out = capsys.readouterr().out
    assert "`eval --suite encounters`: 6 episodes, 2 workers" in out
    assert "| learned |" in out and "| keep |" in out
    assert "COLREG judge:" in out and "ms per episode" in out
