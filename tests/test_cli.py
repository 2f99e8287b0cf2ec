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
