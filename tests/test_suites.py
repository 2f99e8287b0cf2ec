"""Suites: fixed cases, episodes and seeds; ``eval --suite`` sails them and reports the
COLREG figures over all their episodes, in the table, the JSON and the pictures."""

import json

import pytest

from ilfas_cosim.cases.files import load_case_file
from ilfas_cosim.cases.suite import TRAINING_SEEDS_BELOW, list_suites, load_suite
from ilfas_cosim.cli import main
from ilfas_cosim.config import load_config
from ilfas_cosim.cosim.world import load_harbour
from ilfas_cosim.errors import ConfigError

TINY = """
name = "tiny"
seed = 1_000_000_000_000
[[cases]]
case = "imazu/imazu_02"
episodes = 1
[[cases]]
case = "encounters/open_sea_1"
episodes = 2
"""


def test_the_shipped_suites_are_what_the_benchmarks_promise():
    assert {"imazu", "encounters", "paper"} <= set(list_suites())
    harbour = load_harbour(load_config().world.map)
    imazu, encounters, paper = (load_suite(n) for n in ("imazu", "encounters", "paper"))
    assert len(imazu.cases) == 22 and imazu.episodes == 110
    assert encounters.episodes >= 500
    assert [c.case for c in paper.cases] == ["route_only", "inward_2", "outward_4",
                                             "complex_8"]
    seeds = []
    for suite in (imazu, encounters, paper):
        for c in suite.cases:
            load_case_file(c.case, harbour)  # every target places
            seeds += range(c.seed, c.seed + c.episodes)
    assert min(seeds) >= TRAINING_SEEDS_BELOW and len(set(seeds)) == len(seeds)
    maps = {load_case_file(c.case, harbour).harbour.source.name for c in encounters.cases}
    assert maps == {"open_sea.geojson", "harbour.geojson"}  # open sea and the roads


def test_an_unknown_suite_lists_the_known_ones():
    with pytest.raises(ConfigError,
                       match="no suite named 'imazoo'.*known suites: encounters, imazu, paper"):
        load_suite("imazoo")


@pytest.mark.parametrize("text, words", [
    ('name = "x"\nseed = 5\n[[cases]]\ncase = "inward_2"\nepisodes = 1', "clear of training"),
    ('name = "x"\nseed = 1_000_000_000_000\n[[cases]]\ncase = "nope"\nepisodes = 1',
     "no case named 'nope'"),
    ('name = "x"\nseed = 1_000_000_000_000\n[[cases]]\ncase = "inward_2"\nepisodes = 0',
     "episodes: must be an integer >= 1"),
    ('name = "x"\nseed = 1_000_000_000_000', "give at least one [[cases]]"),
])
def test_a_bad_suite_file_is_one_line(tmp_path, text, words):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_suite(str(path))
    assert words in str(e.value) and "\n" not in str(e.value) and "bad.toml" in str(e.value)


def test_eval_suite_sails_every_case_on_its_seeds_and_judges_the_encounters(tmp_path,
                                                                            capsys):
    suite = tmp_path / "tiny.toml"
    suite.write_text(TINY)
    out = tmp_path / "eval.json"
    pictures = tmp_path / "pictures"
    assert main(["eval", "--suite", str(suite), "--policy", "keep", "--workers", "1",
                 "--quiet", "--json", str(out), "--render", str(pictures)]) == 0
    printed = capsys.readouterr().out
    assert "suite tiny with policy keep" in printed and "R15/16" in printed
    r = json.loads(out.read_text())
    s = r["summary"]
    assert s["episodes"] == 3 and [c["seed"] for c in r["cases"]] == [
        1_000_000_000_000, 1_000_000_010_000]
    # Imazu 2: a ship crossing from starboard on a collision course, and own holds on
    imazu = r["cases"][0]["per_episode"][0]
    assert imazu["outcome"] == "collision"
    assert [e["kind"] for e in imazu["detail"]] == ["crossing from starboard"]
    assert not imazu["detail"][0]["complied"] and "collision" in imazu["detail"][0]["failures"]
    assert s["rules"]["15/16"]["applicable"] >= 1 and s["collision_free"] < 1.0
    assert s["reversals_per_minute"] == 0.0 and s["steering_actions"] == 0.0  # keep
    assert {p.name for p in (pictures / "tiny-keep").iterdir()} == {
        "imazu_imazu_02.png", "encounters_open_sea_1.png"}


def test_no_curriculum_trains_on_a_test_or_the_validation_suite():
    from ilfas_cosim.cases.curriculum import list_curricula, load_curriculum

    held_out = {c.case for name in ("imazu", "encounters", "validation")
                for c in load_suite(name).cases}
    for path in list_curricula():
        trained = set(load_curriculum(path).case_names())
        assert not trained & held_out, (path.name, trained & held_out)
    validation = load_suite("validation")
    assert min(c.seed for c in validation.cases) >= 2 * 10**12  # apart from the test suites'


def test_cases_list_names_every_suite(capsys):
    assert main(["cases", "list"]) == 0
    out = capsys.readouterr().out
    for name, episodes in (("imazu", 110), ("encounters", 500), ("paper", 400)):
        assert any(line.split()[:2] == [name, str(episodes)] for line in out.splitlines())
    assert "imazu/imazu_05" in out and "training/encounter_1" in out
