"""``experiment paper`` (issue 8): the small budget end to end, its JSON, resume, bad input."""

import json
import statistics

import pytest

from ilfas_cosim.cli import main
from ilfas_cosim.experiments.paper.design import (
    ARMS,
    BUDGETS,
    ILFAS,
    LOCAL,
    SECTIONS,
    SHIPPED_RUN,
    TARGETS,
)
from ilfas_cosim.experiments.paper.tables import check_targets, spread, steps_ratio
from ilfas_cosim.experiments.paper.training import arm_steps

# one worker runs this file, so its costly module fixture is made once (pytest-xdist)
pytestmark = pytest.mark.xdist_group("paper_small")


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper") / "small"
    assert main(["experiment", "paper", "--budget", "small", "--out", str(out), "--quiet"]) == 0
    return out


def test_small_budget_writes_every_section_for_both_arms(small):
    r = json.loads((small / "paper.json").read_text())
    budget = BUDGETS["small"]
    assert r["budget"]["name"] == "small" and r["machine"]["cpus"] >= 1
    for arm in ("ILFAS", "Random"):
        runs = r["training"][arm]["runs"]
        assert [x["seed"] for x in runs] == list(budget.seeds)
        for x in runs:
            # a run stops at its finish line or at the step budget, never short of both
            assert x["reached"] or x["env_steps_spent"] >= x["env_steps_cap"] >= budget.steps
            assert x["reached"] == (x["env_steps_to_pass"] is not None)
            assert (small / f"{arm.lower()}-seed{x['seed']}" / "metrics.csv").exists()
            made = json.loads((small / f"{arm.lower()}-seed{x['seed']}" / "train.json")
                              .read_text())
            ilfas = r["training"]["ILFAS"]["runs"][budget.seeds.index(x["seed"])]
            assert x["env_steps_cap"] == made["max_env_steps"] == arm_steps(
                next(a for a in ARMS if a.name == arm), budget, ilfas)
    # each Random run is also set against its own seed's ILFAS run, where that passed
    passed = [x["seed"] for x in r["training"]["ILFAS"]["runs"] if x["reached"]]
    assert [x["seed"] for x in r["training"]["ratio_random_over_ilfas"]["per_seed"]] == passed
    # ILFAS went on to its local stage from 4.2's weights, in its own train folder
    local = r["training"][LOCAL]["runs"]
    assert [x["seed"] for x in local] == list(budget.seeds)
    for x in local:
        assert x["stage"] == "pass_in_waterway"
        assert x["reached"] or x["env_steps_spent"] >= budget.local_steps
        made = json.loads((small / f"ilfas-seed{x['seed']}-local" / "train.json").read_text())
        assert made["from_stage"] == "pass_in_waterway"
        assert made["sailing_from"] == str(small / f"ilfas-seed{x['seed']}" / "sailing.pt")
    names = {"ILFAS": "ilfas-seed{}", LOCAL: "ilfas-seed{}-local", "Random": "random-seed{}"}
    collided = False
    for sec in SECTIONS:
        s = r["sections"][sec.number]
        assert s["case"] == sec.case
        for arm, name in names.items():
            # the aggregate is the mean over seeds of the per-run evaluations on disk
            per_run = [json.loads((small / "eval" / f"{name.format(seed)}-{sec.case}.json")
                                  .read_text()) for seed in budget.seeds]
            assert all(p["episodes"] == budget.episodes for p in per_run)
            assert s[arm]["success"]["mean"] == pytest.approx(
                statistics.fmean(p["success"] for p in per_run))
            assert s[arm]["episodes"] == budget.episodes * len(budget.seeds)
            assert 0.0 <= s[arm]["collisions"]["mean"] <= 1.0
            # every episode ends one way, so the table's outcome columns account for all
            assert sum(s[arm][m]["mean"] for m in ("success", "collisions", "timeouts",
                                                   "left_map")) == pytest.approx(1.0)
            # ship-ship collisions by encounter: summed over the runs, within the collisions
            hits = sum(s[arm]["collisions_by"].values())
            assert hits == sum(e["episodes"] for p in per_run
                               for e in p["collisions_by"].values())
            assert hits <= round(s[arm]["collisions"]["mean"] * s[arm]["episodes"])
            collided |= hits > 0
    # the unseen traffic also sailed on the weights the local stage kept along the way
    over = r["over_training"]
    assert sorted(over) == ["4.4", "4.5"]
    for number, o in over.items():
        case = next(sec.case for sec in SECTIONS if sec.number == number)
        assert o["case"] == case
        rows = [x for seed in budget.seeds for x in o["seeds"][str(seed)]]
        for seed in budget.seeds:
            steps = [x["env_steps"] for x in o["seeds"][str(seed)]]
            assert len(steps) == budget.local_steps // budget.local_keep  # 1,024 and 2,048
            assert steps == sorted(steps) and steps[0] >= budget.local_keep
            last = next(x["env_steps_spent"] for x in local if x["seed"] == seed)
            assert steps[-1] == last  # kept at the end: the run's own weights and evaluation
            assert not (small / "eval" / f"ilfas-seed{seed}-local-at{last}-{case}.json").exists()
            for x in o["seeds"][str(seed)]:
                name = ("" if x["env_steps"] == last else f"-at{x['env_steps']}")
                ev = json.loads((small / "eval" / f"ilfas-seed{seed}-local{name}-{case}.json")
                                .read_text())
                assert ev["success"] == x["success"] and ev["episodes"] == budget.episodes
        assert o["success"]["n"] == len(rows)
        assert o["success"]["mean"] == pytest.approx(statistics.fmean(x["success"] for x in rows))
    assert (small / "curves.png").stat().st_size > 10_000
    tables = (small / "tables.md").read_text()
    assert "4.5 Complex Traffic" in tables and "Random / ILFAS steps" in tables
    assert "| timeouts / left map |" in tables
    assert "ILFAS, + local stage" in tables and "local stage (pass_in_waterway" in tables
    assert ("How the ships collided" in tables) == collided
    assert "local stage's weights kept every 1 k env steps" in tables


@pytest.mark.parametrize("section", ["4.1", "4.3", "4.5"])
def test_the_shipped_weights_enter_leave_and_pass_complex_traffic(small, section):
    """The evaluation measures a learned ship: on 100 episodes the shipped weights make
    100% on route_only (arrivals too), inward_2 and complex_8, so at least 3 of the small
    budget's 4 must arrive, far above the 2 k-step runs of the same budget."""
    r = json.loads((small / "paper.json").read_text())
    s = r["sections"][section]
    assert s[SHIPPED_RUN]["success"]["mean"] >= 0.75
    assert s[SHIPPED_RUN]["success"]["mean"] > s["ILFAS"]["success"]["mean"]
    assert s[SHIPPED_RUN]["collisions"]["mean"] <= 0.25


def test_a_second_run_resumes_and_reuses_everything(small, capsys):
    before = json.loads((small / "paper.json").read_text())
    assert main(["experiment", "paper", "--budget", "small", "--out", str(small),
                 "--quiet"]) == 0
    after = json.loads((small / "paper.json").read_text())
    for key in ("training", "sections", "met"):
        assert after[key] == before[key]
    assert "eval " not in capsys.readouterr().err  # nothing evaluated again


def _rows(path):
    """metrics.csv without its wall-clock columns."""
    lines = path.read_text().splitlines()
    keep = [i for i, h in enumerate(lines[0].split(",")) if h not in ("wall_time",
                                                                      "steps_per_s")]
    return [[line.split(",")[i] for i in keep] for line in lines]


def test_on_ray_each_seed_trains_and_evaluates_as_on_the_local_path(small, tmp_path, capsys):
    pytest.importorskip("ray")
    from ilfas_cosim import cluster

    out = tmp_path / "ray"
    try:
        assert main(["experiment", "paper", "--budget", "small", "--seeds", "0", "--out",
                     str(out), "--quiet", "--ray"]) == 0
    finally:
        cluster.stop()  # no Ray daemons left for this file's later tests
    assert "seeds as Ray tasks" in capsys.readouterr().err
    for run in ("ilfas-seed0", "random-seed0", "ilfas-seed0-local"):
        assert _rows(out / run / "metrics.csv") == _rows(small / run / "metrics.csv")
    made = sorted((out / "eval").glob("*.json"))
    assert len(made) == 4 * 4 + 2 * 1  # 4 cases x (3 runs, shipped), 2 unseen x 1 kept set
    for f in made:  # the weights' path and file hash name the folder; NaN is not NaN
        ours, theirs = (json.dumps({k: v for k, v in json.loads(p.read_text()).items()
                                    if k not in ("policy", "sailing_sha256")}, sort_keys=True)
                        for p in (f, small / "eval" / f.name))
        assert ours == theirs, f.name


def test_a_local_run_whose_starting_weights_changed_is_refused(small, tmp_path, capsys):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(small, copy)
    shutil.copy(copy / "ilfas-seed1" / "sailing.pt", copy / "ilfas-seed0" / "sailing.pt")
    capsys.readouterr()
    assert main(["experiment", "paper", "--budget", "small", "--out", str(copy),
                 "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()  # the progress log, then one error
    assert err[-1].startswith("error:") and "started from other weights" in err[-1]
    assert f"delete {copy / 'ilfas-seed0-local'}" in err[-1]
    assert not any("Traceback" in line for line in err)


def test_steps_ratio_is_exact_a_bound_or_undefined():
    passed = [{"reached": True, "env_steps_to_pass": 100, "env_steps_spent": 100},
              {"reached": True, "env_steps_to_pass": 300, "env_steps_spent": 300}]
    assert steps_ratio(passed, [{"reached": True, "env_steps_to_pass": 2000,
                                 "env_steps_spent": 2000}]) == {
        "value": 10.0, "bound": "exact", "per_seed": [], "why": ""}
    bound = steps_ratio(passed, [{"reached": False, "env_steps_to_pass": None,
                                  "env_steps_spent": 1000}])
    assert bound["value"] == 5.0 and bound["bound"] == "at least"
    failed = [{"reached": False, "env_steps_to_pass": None, "env_steps_spent": 900}]
    assert steps_ratio(failed, passed)["value"] is None


def test_each_random_run_is_also_set_against_its_own_seeds_ilfas_run():
    ilfas = [{"seed": 0, "reached": True, "env_steps_to_pass": 100, "env_steps_spent": 100},
             {"seed": 1, "reached": True, "env_steps_to_pass": 300, "env_steps_spent": 300},
             {"seed": 2, "reached": False, "env_steps_to_pass": None, "env_steps_spent": 900}]
    random = [{"seed": 0, "reached": False, "env_steps_to_pass": None, "env_steps_spent": 1000},
              {"seed": 1, "reached": True, "env_steps_to_pass": 600, "env_steps_spent": 600},
              {"seed": 2, "reached": True, "env_steps_to_pass": 500, "env_steps_spent": 500}]
    ratio = steps_ratio(ilfas, random)
    # seed 2's ILFAS did not pass: no ratio for it, and none for the mean either
    assert ratio["value"] is None and ratio["per_seed"] == [
        {"seed": 0, "value": 10.0, "bound": "at least"},
        {"seed": 1, "value": 2.0, "bound": "exact"}]
    both = steps_ratio(ilfas[:2], random[:2])
    assert both["value"] == 1600 / 2 / 200 and both["bound"] == "at least"
    assert [x["value"] for x in both["per_seed"]] == [10.0, 2.0]


def test_randoms_cap_is_ten_times_its_seeds_ilfas_steps_so_an_unpassed_run_decides():
    full, random = BUDGETS["full"], next(a for a in ARMS if a is not ILFAS)
    assert arm_steps(ILFAS, full, None) == full.steps
    assert arm_steps(random, full, {"reached": True, "env_steps_to_pass": 658_432}) == 6_584_320
    # never fewer than ILFAS was allowed, nor without an ILFAS run that passed
    assert arm_steps(random, full, {"reached": True, "env_steps_to_pass": 90_000}) == full.steps
    assert arm_steps(random, full, {"reached": False, "env_steps_to_pass": None}) == full.steps
    ilfas = [{"reached": True, "env_steps_to_pass": n, "env_steps_spent": n}
             for n in (879_616, 658_432, 862_208)]
    # Random stopped at those caps without passing: a lower bound that meets the target
    unpassed = [{"reached": False, "env_steps_to_pass": None,
                 "env_steps_spent": arm_steps(random, full, x)} for x in ilfas]
    ratio = steps_ratio(ilfas, unpassed)
    assert ratio["bound"] == "at least" and ratio["value"] >= TARGETS["steps_ratio"]
    assert check_targets({"training": {"ratio_random_over_ilfas": ratio},
                          "sections": {n: {} for n in TARGETS["success"]}})["steps_ratio"] is True


def test_targets_count_a_lower_bound_only_when_it_clears_the_bar():
    def result(value, bound, success):
        ok = spread([success])
        return {"training": {"ratio_random_over_ilfas": {"value": value, "bound": bound}},
                "sections": {n: {LOCAL: {"success": ok}} for n in ("4.3", "4.4", "4.5")}}

    assert check_targets(result(12.0, "exact", 1.0))["steps_ratio"] is True
    assert check_targets(result(4.0, "exact", 1.0))["steps_ratio"] is False
    assert check_targets(result(4.0, "at least", 1.0))["steps_ratio"] is None
    assert check_targets(result(11.0, "at least", 1.0))["steps_ratio"] is True
    met = check_targets(result(None, "undefined", 0.96))
    assert met == {"steps_ratio": None, "success_4.3": False, "success_4.4": True,
                   "success_4.5": True}
    # the targets judge the ship after its local stage; without one they cannot tell
    old = result(None, "undefined", 1.0)
    old["sections"] = {n: {"ILFAS": v[LOCAL]} for n, v in old["sections"].items()}
    assert check_targets(old)["success_4.4"] is None


@pytest.mark.parametrize("args, words", [
    (["--budget", "huge"], "unknown --budget 'huge'"),
    (["--seeds", "0,x"], "--seeds 0,x"),
])
def test_bad_input_is_one_line(args, words, tmp_path, capsys):
    assert main(["experiment", "paper", "--out", str(tmp_path / "x"), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and words in err[0]


def test_an_out_that_is_a_file_is_refused(tmp_path, capsys):
    f = tmp_path / "taken"
    f.write_text("keep me")
    assert main(["experiment", "paper", "--out", str(f)]) == 2
    assert "is a file" in capsys.readouterr().err
    assert f.read_text() == "keep me"


def test_a_run_trained_under_another_step_cap_is_refused_not_carried_on(small, tmp_path,
                                                                         capsys, monkeypatch):
    """Its learning rate annealed over the old cap: carried on, it would jump back up."""
    import shutil
    from dataclasses import replace

    from ilfas_cosim.experiments.paper import design

    copy = tmp_path / "copy"
    shutil.copytree(small, copy)
    monkeypatch.setitem(design.BUDGETS, "small", replace(BUDGETS["small"], steps=4_096))
    capsys.readouterr()
    assert main(["experiment", "paper", "--budget", "small", "--out", str(copy),
                 "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("error:") and "cap of 2,048 env steps" in err[-1]
    assert "gives it 4,096" in err[-1] and f"delete {copy / 'ilfas-seed0'}" in err[-1]
    assert json.loads((copy / "ilfas-seed0" / "train.json").read_text())["env_steps"] < 4_096
