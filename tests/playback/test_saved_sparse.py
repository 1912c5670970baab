"""Saved agents with sparse OVF storage: only the stored rows in the file, a round trip that acts
as the live agent, and files written before sparse storage (dense weights) loading into it."""

import dataclasses
from pathlib import Path

import pytest
import torch

from neorl_torch.agent.config import AgentConfig
from neorl_torch.envs.config import WaterWorldConfig
from neorl_torch.envs.torchrl_env import WaterWorldTorchEnv
from neorl_torch.playback import load_agent
from neorl_torch.train.agent_file import read_agent_file, write_agent_file
from neorl_torch.train.config import TrainConfig
from neorl_torch.train.neorl_saved import neorl_payloads, saved_config
from neorl_torch.train.trainer import NeoRLTrainer

WORLD = WaterWorldConfig()
RUN_IDS = [0, 1, 2]
AGENT = {"modalities": ["pc", "ovc"], "resolutions": [2, 3], "velocity_tiles": 3,
         "step_size": "count", "exploration_bonus": 0.1, "ovf_storage": "sparse"}
#: Two runs saved by the code before sparse storage (a504118), with their actions and action
#: values on 25 steps of fresh worlds (seed 11): tests/playback/data/dense-v2-agent/README.md.
OLD_FILES = Path(__file__).parent / "data" / "dense-v2-agent"


@pytest.fixture(scope="module")
def trained_sparse(tmp_path_factory):
    config = TrainConfig(name="sparse", runs=3, minutes=0.5, seed=4, agent=AgentConfig(**AGENT))
    trainer = NeoRLTrainer(config, None, tensorboard=False, progress=False)
    trainer.train()
    assert all(layer.storage == "sparse" for layer in trainer.agent.layers.values())
    cfg = saved_config("sparse", "waterworld", {"agent": AGENT}, WORLD, 4, 0.5, trainer.agent)
    folder = tmp_path_factory.mktemp("sparse")
    for p in neorl_payloads(trainer.agent, cfg, RUN_IDS, trainer.step):
        write_agent_file(folder / f"run_{p['run']:04d}.pt", p)
    return trainer, folder


def _same_actions(live, loaded, steps=25, seed=11):
    env = WaterWorldTorchEnv(len(RUN_IDS), WORLD, seed=seed, world_ids=RUN_IDS)
    td = env.reset()
    for t in range(steps):
        a = live(td.clone()).get("action")
        b = loaded(td.clone()).get("action")
        assert torch.equal(a, b), f"step {t}: live {a.tolist()} loaded {b.tolist()}"
        td = env.step(td.set("action", a)).get("next")


def test_a_file_holds_only_the_rows_its_run_stored(trained_sparse):
    trainer, folder = trained_sparse
    for r, run in enumerate(RUN_IDS):
        state = read_agent_file(folder / f"run_{run:04d}.pt")["state"]
        for name, layer in trainer.agent.layers.items():
            used = int(layer.used[r])
            assert state[f"layers.{name}.weights"].shape == (used,)
            assert torch.equal(state[f"layers.{name}.weights"], layer.weights[r, :used])
            assert torch.equal(state[f"layers.{name}.rows"], layer.rows[r])
            assert used < layer.num_parameters()  # some features were never visited


def test_a_sparse_round_trip_acts_and_learns_as_the_live_agent(trained_sparse):
    trainer, folder = trained_sparse
    loaded = load_agent(folder)
    for name, layer in trainer.agent.layers.items():
        assert loaded.agent.layers[name].storage == "sparse"
        assert torch.equal(loaded.agent.layers[name].dense_weights(), layer.dense_weights())
        assert torch.equal(loaded.agent.layers[name].rows, layer.rows)
        assert torch.equal(loaded.agent.layers[name].used, layer.used)
    _same_actions(trainer.agent, loaded)


def test_files_written_before_sparse_storage_load_and_act_as_they_did():
    expected = torch.load(OLD_FILES / "expected.pt", weights_only=True)
    loaded = load_agent(OLD_FILES)
    layer = loaded.agent.layers["pc"]
    # The files' configs say nothing of storage, so "auto": dense, which these files are too;
    # dense files into a sparse layer: tests/agent/test_ovf_storage.py's round trips.
    assert layer.storage == "dense"
    raw = torch.stack([read_agent_file(OLD_FILES / f"run_{r:04d}.pt")["state"]["layers.pc.weights"]
                       for r in (0, 1)])
    assert raw.shape == (2, layer.num_parameters())  # the dense layout of the old code
    dense = dataclasses.replace(AgentConfig(**loaded.config["params"]["agent"]),
                                ovf_storage="dense")
    from neorl_torch.agent.config import build_agent

    reference = build_agent(dense, [0, 1], loaded.config["seed"], world=WORLD).layers["pc"]
    reference.weights.copy_(raw)
    assert torch.equal(layer.dense_weights(), reference.dense_weights())
    assert (layer.used == raw.shape[1]).all()  # a dense layer holds every row
    env = loaded.make_env(seed=11)
    td = env.reset()
    for t in range(expected["actions"].shape[0]):
        td = loaded(td)
        assert torch.equal(td.get("action"), expected["actions"][t]), t
        assert torch.equal(td.get("action_value"), expected["action_values"][t]), t
        td = env.step(td).get("next")
