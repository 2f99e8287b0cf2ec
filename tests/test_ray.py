"""Ray as the distributed engine: the same figures as the local path, actors restarted when
they die, and one line for a cluster that cannot be used.

Every test here runs on one local Ray cluster (this machine's cores), started by the first and
shared by the rest: they keep to one xdist worker so the machine holds one cluster.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import threading

import pytest

from ilfas_cosim.cli import main

pytest.importorskip("ray")
pytestmark = pytest.mark.xdist_group("ray")


@pytest.fixture(autouse=True, scope="module")
def _one_cluster():
    """The tests share one local cluster, stopped after the last: no Ray daemons linger in
    the worker process for the tests that come after."""
    yield
    from ilfas_cosim import cluster

    cluster.stop()


def _rows(path):
    """metrics.csv without its wall-clock columns."""
    lines = path.read_text().splitlines()
    keep = [i for i, h in enumerate(lines[0].split(",")) if h not in ("wall_time",
                                                                      "steps_per_s")]
    return [[line.split(",")[i] for i in keep] for line in lines]


def test_train_on_ray_gives_the_local_paths_metrics(tmp_path, capsys):
    runs = {}
    for name, extra in (("local", []), ("ray", ["--ray"])):
        out = tmp_path / name
        assert main(["train", "--curriculum", "ilfas", "--out", str(out), "--steps", "1024",
                     "--rollout", "256", "--workers", "2", "--seed", "3", "--quiet",
                     *extra]) == 0
        runs[name] = _rows(out / "metrics.csv")
    assert len(runs["local"]) >= 3 and runs["ray"] == runs["local"]
    assert "2 rollout actors on Ray" in capsys.readouterr().err


def test_a_rollout_actor_killed_mid_run_is_restarted_and_the_run_finishes(tmp_path,
                                                                          monkeypatch):
    from ilfas_cosim.config import load_config
    from ilfas_cosim.rl.ppo import PPOConfig
    from ilfas_cosim.rl.train import TrainConfig, Trainer

    pids: list[int] = []
    original = Trainer.make_pool

    def make_pool(self):
        pool = original(self)
        pid = pool.places[0][1]
        pids.append(pid)
        threading.Timer(1.0, os.kill, (pid, signal.SIGKILL)).start()  # mid-rollout
        collect = pool.collect

        def watched(*args, **kwargs):
            batches = collect(*args, **kwargs)
            pids.append(pool.ray.get(pool.actors[0].where.remote())[1])
            return batches

        pool.collect = watched
        return pool

    monkeypatch.setattr(Trainer, "make_pool", make_pool)
    tc = TrainConfig(curriculum="ilfas", out=tmp_path / "run", seed=1, workers=2,
                     max_env_steps=3072, ray="local", ppo=PPOConfig(rollout_steps=256))
    summary = Trainer(load_config(None), tc, log=lambda msg: None).train(progress=False)
    assert summary["stop"] == "step budget spent" and summary["env_steps"] >= 3072
    assert pids[0] not in pids[-1:], "actor 0 should run in a new process after the kill"


def test_eval_on_ray_gives_the_same_figures(tmp_path):
    figures = {}
    for name, extra in (("local", ["--workers", "2"]), ("ray", ["--workers", "2", "--ray"])):
        out = tmp_path / f"{name}.json"
        assert main(["eval", "--case", "route_only", "inward_2", "--policy", "scripted",
                     "--episodes", "10", "--quiet", "--json", str(out), *extra]) == 0
        figures[name] = json.loads(out.read_text())
    assert figures["ray"] == figures["local"]
    assert {r["episodes"] for r in figures["ray"]} == {10}


def _ours(pid: int) -> bool:
    """A worker of this test process's own Ray cluster: under its raylet, so under us."""
    from pathlib import Path

    for _ in range(4):
        try:
            pid = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            return False
        if pid == os.getpid():
            return True
    return False


def _kill_task(name: bytes, killed: list, ready=lambda: True, timeout: float = 120.0) -> None:
    """SIGKILL the first of our Ray workers running the task ``name`` (Ray names a worker
    process after the task it runs), once ``ready()``."""
    import time
    from pathlib import Path

    deadline = time.monotonic() + timeout
    while not killed and time.monotonic() < deadline:
        if ready():
            for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
                try:
                    running = name in cmdline.read_bytes()
                except OSError:  # the process ended meanwhile
                    continue
                if running and _ours(int(cmdline.parent.name)):
                    os.kill(int(cmdline.parent.name), signal.SIGKILL)
                    killed.append(int(cmdline.parent.name))
                    return
        time.sleep(0.05)


def test_an_evaluation_task_killed_mid_job_is_retried_with_the_same_figures(tmp_path):
    """A Ray worker process sailing a job dies (SIGKILL): Ray retries the task, which sails
    the job's episodes again from their seeds, so the figures are the local path's."""
    from ilfas_cosim.config import load_config
    from ilfas_cosim.rl.evaluate import evaluate

    config = load_config(None)
    local = evaluate(config, "route_only", "scripted", 16, workers=1)
    killed = []

    killer = threading.Thread(target=_kill_task, args=(b"sail_job", killed))
    killer.start()
    on_ray = evaluate(config, "route_only", "scripted", 16, workers=2, ray="local")
    killer.join()
    assert killed, "no evaluation task was found to kill"
    assert json.dumps(on_ray, sort_keys=True) == json.dumps(local, sort_keys=True)


@pytest.mark.parametrize("argv, message", [
    (["train", "--ray", "127.0.0.1:1", "--steps", "10"], "no Ray cluster answers there"),
    (["eval", "--case", "route_only", "--ray", "nowhere"], "not an address"),
    (["train", "--ray", "--workers", "0"], "give --workers 1 or more"),
    (["train", "--ray", "--live"], "drop one of the two"),
])
def test_an_unusable_cluster_is_one_line_and_nothing_is_written(tmp_path, capsys, argv,
                                                                message):
    out = tmp_path / "run"
    argv = argv + (["--out", str(out)] if argv[0] == "train" else [])
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and message in err[0]
    assert not out.exists()


def test_ray_missing_is_one_line_that_says_how_to_install_it(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    assert main(["eval", "--case", "route_only", "--ray", "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "pip install 'ilfas-cosim[ray]'" in err


def test_a_node_that_cannot_import_the_project_is_named_as_such():
    from ilfas_cosim.cluster import actor_error

    e = actor_error("rollout actor", RuntimeError(
        "Traceback ...\nModuleNotFoundError: No module named 'ilfas_cosim'"))
    assert "cannot import ilfas_cosim; install the project with its dependencies on every " \
        "node" in str(e)


def test_a_sweep_on_ray_gives_the_local_sweeps_table(tmp_path):
    from tests.test_sweep import sweep_file

    f = sweep_file(tmp_path, '"ppo.entropy_coef" = [0.001, 0.01]')
    results = {}
    for name, extra in (("local", []), ("ray", ["--ray"])):
        out = tmp_path / name
        assert main(["sweep", f, "--out", str(out), "--quiet", *extra]) == 0
        results[name] = json.loads((out / "sweep.json").read_text())
    assert results["ray"]["table"] == results["local"]["table"]
    strip = [[{k: v for k, v in r.items() if k != "folder"} for r in res["runs"]]
             for res in results.values()]
    assert strip[0] == strip[1] and len(strip[0]) == 2


def test_a_sweep_run_whose_task_is_killed_resumes_from_its_checkpoint(tmp_path):
    """The process training a sweep's run dies after its first checkpoint: Ray retries the
    task, the run resumes from the checkpoint (as a second sweep would) and finishes."""
    from tests.test_sweep import sweep_file

    f = sweep_file(tmp_path, '"ppo.entropy_coef" = [0.001]')
    text = open(f).read().replace("steps = 1024", "steps = 4096")  # 16 iterations, the
    open(f, "w").write(text.replace("keep_every = 512", "keep_every = 2048"))  # 10th saves
    out = tmp_path / "out"
    checkpoint = out / "entropy_coef=0.001" / "seed0" / "checkpoint.pt"
    killed: list[int] = []
    killer = threading.Thread(target=_kill_task, args=(b"_sweep_task", killed,
                                                       checkpoint.exists))
    killer.start()
    assert main(["sweep", f, "--out", str(out), "--quiet", "--ray"]) == 0
    killer.join()
    assert killed, "the run's task was not found to kill"
    made = json.loads((checkpoint.parent / "train.json").read_text())
    assert made["env_steps"] >= 4096 and made["stop"] == "step budget spent"
    assert len(json.loads((out / "sweep.json").read_text())["runs"]) == 1
