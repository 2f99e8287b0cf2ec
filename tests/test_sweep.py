"""``sweep FILE.toml``: settings over seeds, ranked by validation, resumable; bad files are
one line."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from ilfas_cosim.cli import main
from ilfas_cosim.config import load_config
from ilfas_cosim.experiments.sweep import label, load_sweep
from ilfas_cosim.paths import project_root

VALIDATION = """name = "tiny_validation"
description = "tests"
seed = 3_000_000_000_000
[[cases]]
case = "validation/open_sea_east"
episodes = 2
"""


def sweep_file(tmp_path, settings: str, extra: str = "", train: str = "") -> str:
    (tmp_path / "val.toml").write_text(VALIDATION)
    f = tmp_path / "sweep.toml"
    f.write_text(f'name = "tiny"\nseeds = [0]\n{extra}\n[train]\ncurriculum = "ilfas"\n'
                 f'steps = 1024\nkeep_every = 512\nvalidate = "{tmp_path / "val.toml"}"\n'
                 f'workers = 1\nrollout = 256\n{train}\n[settings]\n{settings}\n')
    return str(f)


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """A grid over a config key: the step penalty, -0.01 and -1 per decision."""
    tmp = tmp_path_factory.mktemp("sweep")
    f = sweep_file(tmp, '"rewards.step" = [-0.01, -1.0]')
    out = tmp / "out"
    # episodes of 40 decisions, so some end (and pay their returns) within the tiny budget
    text = (project_root() / "config.toml").read_text()
    assert "\nmax_time = 1800.0" in text
    cfg = tmp / "config.toml"
    cfg.write_text(text.replace("\nmax_time = 1800.0", "\nmax_time = 120.0"))
    assert main(["sweep", f, "--out", str(out), "--config", str(cfg), "--quiet"]) == 0
    return f, out


def test_a_grid_sweep_trains_each_setting_and_ranks_them_on_validation(swept):
    _, out = swept
    result = json.loads((out / "sweep.json").read_text())
    assert [r["setting"] for r in result["runs"]] == [{"rewards.step": -0.01},
                                                      {"rewards.step": -1.0}]
    scores = [r["score"]["mean"] for r in result["table"]]
    assert scores == sorted(scores, reverse=True) and len(scores) == 2
    for run in result["runs"]:
        folder = out / label(run["setting"]) / "seed0"
        with open(folder / "validation.csv") as fh:
            rows = list(csv.DictReader(fh))
        assert len(rows) == 2 and run["score"] == max(float(r["score"]) for r in rows)
        assert (folder / "best.pt").exists()
    assert "No test suite took part" in (out / "sweep.md").read_text()


def test_a_config_setting_reaches_the_rollout_workers(swept):
    """The step penalty is paid in the workers' episodes: -1 a decision sinks the returns."""
    _, out = swept

    def returns(setting):
        with open(out / setting / "seed0" / "metrics.csv") as fh:
            return [float(r["episode_return"]) for r in csv.DictReader(fh)
                    if r["episode_return"] not in ("", "nan")]

    cheap, dear = returns("step=-0.01"), returns("step=-1.0")
    assert cheap and dear and max(dear) < min(cheap) - 5.0


def test_a_second_sweep_reuses_the_runs_done(swept, capsys):
    f, out = swept
    before = json.loads((out / "sweep.json").read_text())
    cfg = str(Path(f).parent / "config.toml")  # the fixture's config
    assert main(["sweep", f, "--out", str(out), "--config", cfg, "--quiet"]) == 0
    assert "validation (" not in capsys.readouterr().err  # nothing trained or sailed again
    assert json.loads((out / "sweep.json").read_text())["table"] == before["table"]


def test_a_random_search_draws_the_same_settings_from_its_seed(tmp_path):
    f = sweep_file(tmp_path, '"ppo.learning_rate" = { low = 1e-4, high = 1e-2, log = true }\n'
                             '"ppo.epochs" = [4, 10]',
                   extra='search = "random"\nsamples = 5\nseed = 7')
    a, b = (load_sweep(f, load_config(None)) for _ in range(2))
    assert a.points == b.points and len(a.points) == 5
    assert all(1e-4 <= p["ppo.learning_rate"] <= 1e-2 and p["ppo.epochs"] in (4, 10)
               for p in a.points)
    assert len({p["ppo.learning_rate"] for p in a.points}) == 5


@pytest.mark.parametrize("settings, train, words", [
    ('"ppo.entropy" = [0.1]', "", "unknown setting 'ppo.entropy'; ppo fields"),
    ('"reward.step" = [0.1]', "", "unknown setting 'reward.step'; a config key is SECTION.KEY"),
    ('"rewards.stepp" = [0.1]', "", "unknown key 'stepp'"),
    ('"rewards.step" = ["x"]', "", "must be a number"),
    ("learning_rate = [0.1]", "", "unknown setting 'learning_rate'; vary curriculum"),
    ('"ppo.epochs" = 4', "", "must be a list of values for a grid search"),
    ('"ppo.epochs" = [4]', "worker = 1", "[train] unknown setting 'worker'"),
    ('"ppo.epochs" = [4]', 'validate = "imazu"', "is a test suite"),
    ('"rewards.helm_reversal" = [-0.05]', 'curriculum = "ilfas_taught"\nfrom_stage = '
     '"keep_clear_at_sea"', "stage keep_clear_at_sea of ilfas_taught sets helm_reversal"),
])
def test_a_bad_sweep_file_is_one_line_and_nothing_is_written(tmp_path, capsys, settings,
                                                              train, words):
    f = sweep_file(tmp_path, settings, train=train)
    for key in ("validate", "curriculum"):  # a second key of these: drop the first
        if f"{key} =" in train:
            text = open(f).read()
            line = next(ln for ln in text.splitlines() if ln.startswith(f"{key} ="))
            open(f, "w").write(text.replace(line + "\n", "", 1))
    out = tmp_path / "out"
    assert main(["sweep", f, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and words in err[0], err
    assert not out.exists()


def test_a_missing_sweep_file_is_one_line(tmp_path, capsys):
    assert main(["sweep", str(tmp_path / "none.toml")]) == 2
    assert "does not exist" in capsys.readouterr().err
