"""The recorder's writer: steps that queue up in its pipe share chunks and all read back."""

import multiprocessing as mp
import pickle
import threading

import numpy as np
from mcap.reader import make_reader

from ilfas_cosim.cases.model import load_case_file
from ilfas_cosim.cases.traffic import CaseTraffic
from ilfas_cosim.config import load_config
from ilfas_cosim.cosim.world import load_harbour
from ilfas_cosim.recording import recorder as rec_mod
from ilfas_cosim.recording.reader import read_episode


def test_steps_queued_in_the_pipe_share_chunks_and_all_read_back(tmp_path):
    config = load_config()
    harbour = load_harbour(config.world.map)
    traffic = CaseTraffic(load_case_file("inward_2", harbour), config, harbour)
    sim = traffic.sim
    obs = traffic.reset(0)
    ours, theirs = mp.Pipe()
    rec = object.__new__(rec_mod.Recorder)  # a recorder whose writer runs in a thread
    rec.dir, rec.run_id, rec._conn = tmp_path, "t", ours
    path = rec.start(sim, "inward_2", 0, 0, traffic.case_file.text, config)
    states = []
    for step in range(30):  # queued before the writer runs: it must batch them
        actions = np.ones((len(sim.ids), 2), int)
        rec.step(sim, step, obs, actions, np.zeros(len(sim.ids)), [])
        states.append(sim.execution.states.copy())
        obs, _, _ = sim.step(actions)
    writer = threading.Thread(target=rec_mod._writer_main, args=(theirs,))
    writer.start()
    assert ours.recv_bytes() == b"ready"
    rec.end({"case": "inward_2", "episode": 0, "steps": 29, "complete": True})
    ours.send_bytes(pickle.dumps({"kind": "stop"}))
    writer.join(10)
    sim.close()

    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert len(summary.chunk_indexes) < 10  # map + 30 steps: they shared chunks
    ep = read_episode(path)
    assert ep.steps == 29
    np.testing.assert_array_equal(ep.states()[:, 0, :2], np.array(states)[:, 0, :2])
