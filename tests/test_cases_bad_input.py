"""Malformed case files and curricula: one line with file, field (or line) and the fix,
exit code 2, never a traceback; the shipped files all validate."""

import pytest

from ilfas_cosim.cli import main
from ilfas_cosim.paths import project_root

GOOD = """name = "t"
neighbours = 1
[own]
start = [1000.0, -300.0, 180.0]
goal = "offshore_south"
[[cases]]
index = 1
name = "inbound"
vessel = "ferry"
ships = 1
start = [-1000.0, 75.0, 0.0]
goal = "berth_2"
[[cases.events]]
index = 1
name = "channel"
waypoint = [300.0, 75.0]
actions = [{ action = "Speed", speed = 4.0 }]
[[cases.events]]
index = 2
name = "berth"
waypoint = "berth_2"
actions = [{ action = "Stay", duration = 60.0 }]
"""

BAD_CASES = {
    "unknown_action": (GOOD.replace('action = "Stay"', 'action = "Hover"'),
                       "cases[0].events[1].actions[0]: unknown action 'Hover'; known actions: "
                       "Cycle, Random, Speed, Stay"),
    "waypoint_on_land": (GOOD.replace("waypoint = [300.0, 75.0]", "waypoint = [2000.0, 0.0]"),
                         "cases[0].events[0].waypoint: (2000, 0) is on land or a structure"),
    "events_out_of_order": (GOOD.replace("index = 2\nname = \"berth\"",
                                         "index = 3\nname = \"berth\""),
                            "cases[0].events[1].index: events out of order: expected index 2"),
    "missing_field": (GOOD.replace('vessel = "ferry"\n', ""),
                      "cases[0].vessel: missing field 'vessel'"),
    "too_many_ships": (GOOD.replace("neighbours = 1", "neighbours = 3"),
                       "neighbours: 3 ships allocated but the cases define only 1"),
    "toml_syntax": (GOOD.replace('name = "channel"', 'name = "channel'),
                    "TOML syntax error"),
    "unknown_vessel": (GOOD.replace('vessel = "ferry"', 'vessel = "hovercraft"'),
                       "cases[0].vessel: unknown vessel preset 'hovercraft'"),
    "unknown_point": (GOOD.replace('waypoint = "berth_2"', 'waypoint = "berth_9"'),
                      "cases[0].events[1].waypoint: no destination or berth named 'berth_9'"),
    "start_outside_map": (GOOD.replace("start = [-1000.0, 75.0, 0.0]",
                                       "start = [-9000.0, 75.0, 0.0]"),
                          "cases[0].start: (-9000, 75) is outside the map"),
    "bad_parameter": (GOOD.replace("duration = 60.0", "duration = -5.0"),
                      "Stay: duration must be > 0 s"),
    "speed_range_backwards": (GOOD.replace("speed = 4.0 }", "speed = 4.0, up_to = 3.0 }"),
                              "Speed: up_to must be in [speed, 30] m/s (speed = 4.0)"),
    "unknown_parameter": (GOOD.replace("speed = 4.0 }", "speed = 4.0, knots = 8 }"),
                          "Speed has no parameter 'knots'"),
    "cycle_too_tight": (GOOD.replace('{ action = "Stay", duration = 60.0 }',
                                     '{ action = "Cycle", duration = 60.0, within = 10.0 }'),
                        "Cycle within 10 m is tighter than a ferry (L 55 m) can circle"),
    "same_berth_column": (GOOD.replace("ships = 1", "ships = 2\nspacing = 300.0")
                          .replace("neighbours = 1", "neighbours = 2"),
                          "all 2 ships would end their case holding the same spot"),
    "column_on_land": (GOOD.replace("ships = 1", "ships = 2\nspacing = 300.0")
                       .replace("start = [-1000.0, 75.0, 0.0]", "start = [1100.0, 75.0, 180.0]")
                       .replace("neighbours = 1", "neighbours = 2"),
                       "(ship 2 of the column)"),
    "own_missing": (GOOD.replace("[own]\nstart = [1000.0, -300.0, 180.0]\n"
                                 "goal = \"offshore_south\"\n", ""),
                    "own: missing field 'own'"),
    "wrong_type": (GOOD.replace("ships = 1", 'ships = "one"'),
                   "cases[0].ships: must be an integer, got 'one'"),
    "own_alternative_on_land": (GOOD.replace('goal = "offshore_south"\n[[cases]]',
                                             'goal = "offshore_south"\n[[own.alternatives]]\n'
                                             'start = [2000.0, 0.0, 0.0]\ngoal = "berth_1"\n'
                                             '[[cases]]'),
                                "own.alternatives[0].start: (2000, 0) is on land"),
    "keep_clear_not_bool": (GOOD.replace("ships = 1", 'ships = 1\nkeep_clear = "yes"'),
                            "cases[0].keep_clear: must be true or false, got 'yes'"),
    "own_unknown_field": (GOOD.replace('goal = "offshore_south"\n[[cases]]',
                                       'goal = "offshore_south"\nroute = 3\n[[cases]]'),
                          "own: unknown field(s) route"),
}

BAD_CURRICULA = {
    "unknown_case": ('[[stages]]\nname = "a"\ncases = { nowhere_9 = 1.0 }\n',
                     "stages[0].cases: no case named 'nowhere_9'"),
    "bad_threshold": ('[promotion]\nthreshold = 1.5\n[[stages]]\nname = "a"\n'
                      'cases = { route_only = 1.0 }\n', "promotion.threshold must be in (0, 1]"),
    "no_stages": ('name = "empty"\n', "no [[stages]]"),
    "bad_kind": ('[[stages]]\nname = "a"\nkind = "regional"\ncases = { route_only = 1.0 }\n',
                 "stages[0].kind must be 'global' or 'local'"),
    "bad_weight": ('[[stages]]\nname = "a"\ncases = { route_only = 0 }\n',
                   "stages[0].cases.route_only: weight must be > 0"),
}


def test_the_good_template_is_valid(tmp_path, capsys):
    path = tmp_path / "good.toml"
    path.write_text(GOOD)
    assert main(["cases", "validate", str(path)]) == 0
    assert "ok" in capsys.readouterr().out


@pytest.mark.parametrize("name", sorted(BAD_CASES))
def test_malformed_case_file_is_one_clear_line(name, tmp_path, capsys):
    text, expected = BAD_CASES[name]
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    assert main(["cases", "validate", str(path)]) == 2
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1, err
    assert str(path) in lines[0] and expected in lines[0], lines[0]
    assert "Traceback" not in err


@pytest.mark.parametrize("name", sorted(BAD_CURRICULA))
def test_malformed_curriculum_is_one_clear_line(name, tmp_path, capsys):
    text, expected = BAD_CURRICULA[name]
    folder = tmp_path / "curricula"
    folder.mkdir()
    path = folder / f"{name}.toml"
    path.write_text(text)
    assert main(["cases", "validate", str(path)]) == 2
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and str(path) in lines[0] and expected in lines[0], err


def test_toml_syntax_error_names_the_line(tmp_path, capsys):
    path = tmp_path / "syntax.toml"
    path.write_text(GOOD.replace('name = "channel"', 'name = "channel'))
    assert main(["cases", "validate", str(path)]) == 2
    assert "line 15" in capsys.readouterr().err


def test_one_bad_file_does_not_hide_the_others(tmp_path, capsys):
    good, bad = tmp_path / "good.toml", tmp_path / "bad.toml"
    good.write_text(GOOD)
    bad.write_text(BAD_CASES["unknown_action"][0])
    assert main(["cases", "validate", str(bad), str(good)]) == 2
    out, err = capsys.readouterr()
    assert "ok" in out and str(good) in out and "1 of 2 file(s) invalid" in err


def test_every_shipped_case_file_and_curriculum_validates(capsys):
    assert main(["cases", "validate"]) == 0
    out = capsys.readouterr().out
    shipped = sorted(p.stem for p in (project_root() / "cases").glob("*.toml")
                     if p.stem != "demo_traffic")
    for name in shipped + ["ilfas", "random"]:
        assert f"/{name}.toml" in out


def test_validate_takes_the_names_of_shipped_cases_and_curricula(capsys):
    assert main(["cases", "validate", "slow_pair", "ilfas"]) == 0
    out = capsys.readouterr().out
    assert "/cases/slow_pair.toml  (case file" in out and "/ilfas.toml  (curriculum" in out
    assert main(["cases", "validate", "no_such_case"]) == 2
    err = capsys.readouterr().err
    assert "no_such_case: no such file, nor a case or curriculum of that name" in err


def test_cases_list_and_show(tmp_path, capsys):
    assert main(["cases", "list"]) == 0
    out = capsys.readouterr().out
    for name in ("inward_2", "outward_4", "complex_8", "dock_standby", "recreation_zone",
                 "random_4", "ilfas", "random"):
        assert name in out
    png = tmp_path / "inward.png"
    assert main(["cases", "show", "inward_2", "--png", str(png)]) == 0
    out = capsys.readouterr().out
    assert "inbound_ferry" in out and "Stay(duration=120.0)" in out
    assert png.stat().st_size > 20_000 and png.read_bytes()[:4] == b"\x89PNG"


def test_cases_show_of_a_curriculum_lists_its_stages_in_order(tmp_path, capsys, monkeypatch):
    from ilfas_cosim.cases.curriculum import find_curriculum, load_curriculum

    monkeypatch.chdir(tmp_path)  # no picture is drawn for a curriculum
    for name in ("ilfas", str(find_curriculum("ilfas"))):
        assert main(["cases", "show", name]) == 0
        out = capsys.readouterr().out.splitlines()
        assert out[0].startswith("curriculum ilfas: ")
        stages = [ln.split(". ", 1)[1].split(" (")[0] for ln in out if ln[:5].strip()[:1]
                  .isdigit()]
        assert stages == [s.name for s in load_curriculum("ilfas").stages]
        waterway = next(i for i, ln in enumerate(out) if "pass_in_waterway" in ln)
        assert "column_3v x2, crossing_6 x1" in out[waterway]
        assert any("cpa_between_hulls = 1" in ln for ln in out[waterway:waterway + 4])
    assert not list(tmp_path.iterdir())


def test_cases_show_unknown_name_is_one_line(capsys):
    assert main(["cases", "show", "nowhere_9"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: no case named 'nowhere_9'") and "known cases" in err
