"""Saved neoRL agents on the water maze: for latent agents the encoder and tile bounds travel in
the file; the recommended agent's options (count steps, exploration bonus, position x velocity
tiles) survive the round trip on both navigation spaces."""

import re

import pytest
import torch

from neorl_torch.cli import main
from neorl_torch.envs.maze_encoder import EncoderConfig, train_encoder
from neorl_torch.envs.watermaze import WaterMazeConfig
from neorl_torch.playback import load_agent
from neorl_torch.studies.neorl_arm import _maze_parts, validate_neorl
from neorl_torch.train.agent_file import write_agent_file
from neorl_torch.train.chunks import ChunkRequest
from neorl_torch.train.neorl_saved import neorl_payloads, saved_config

#: The recommended maze agent's options (configs/watermaze-recommended.yaml), velocity tiles
#: fewer so that the test stays small.
RECOMMENDED = {"step_size": "count", "gamma": 0.95, "exploration_bonus": 0.1, "velocity_tiles": 3}

#: A tiny encoder (about a second to train), as tests/envs/test_maze_encoder.py makes.
TINY = {"num_worlds": 2, "steps_per_world": 300, "frame_stride": 2, "eval_worlds": 1,
        "batch_size": 32, "channels": (8, 8), "decoder_hidden": 16}
RUN_IDS = [0, 1]
MAZE = WaterMazeConfig()


def _stack(transitions):
    common = set(transitions[0].keys(True, True)).intersection(
        *(t.keys(True, True) for t in transitions))
    return torch.stack([t.select(*common) for t in transitions], dim=1)


@pytest.fixture(scope="module", autouse=True)
def _one_torch_thread():
    """One torch thread, as eval and training set: two, beside numba's OpenMP threads on a busy
    CPU, make each small convolution of the encoder 10 to 100 times slower."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def train_and_save(folder, name: str, params: dict):
    """2 neoRL maze runs that learned 4 game seconds (20 batches of 10 steps, learning as in
    training), saved under ``folder / "agents"``; returns the live agents, their env, the state."""
    request = ChunkRequest(arm=name, kind="neorl", params=params, run_ids=RUN_IDS,
                           seed=7, minutes=0.2, world=MAZE, task="watermaze")
    env, agent = _maze_parts(request, validate_neorl(params, "L", "watermaze"), 7)
    td, steps = env.reset(), 0
    for _ in range(20):
        transitions = []
        for _ in range(10):
            td = env.step(agent(td))
            transitions.append(td.clone())
            td = td.get("next").clone()
        agent.learn(_stack(transitions))
        steps += 10
    config = saved_config(name, "watermaze", params, MAZE, 7, 0.2, agent)
    agents = folder / "agents"
    for p in neorl_payloads(agent, config, RUN_IDS, steps):
        write_agent_file(agents / f"run_{p['run']:04d}.pt", p)
    return agent, env, td, agents


@pytest.fixture(scope="module")
def trained_latent(tmp_path_factory):
    """The recommended latent agent, trained and saved; the encoder file is gone before
    anything loads (the agent file carries it)."""
    folder = tmp_path_factory.mktemp("latent")
    encoder = folder / "encoder.pt"
    train_encoder(EncoderConfig(epochs=1, **TINY), encoder)
    params = {"modality": "latent", "encoder": str(encoder), "pairs": [[0, 1], [2, 3]],
              "calibration_steps": 100, "agent": RECOMMENDED}
    saved = train_and_save(folder, "neoRL latent", params)
    encoder.unlink()
    return saved


def assert_acts_alike(live, loaded, env, td, steps: int = 15) -> None:
    """The same actions on the same states (the maze driven by the live agent), and the same
    features of them."""
    for t in range(steps):
        a = live(td.clone()).get("action")
        b = loaded(td.clone()).get("action")
        assert torch.equal(a, b), f"step {t}: live {a.tolist()} loaded {b.tolist()}"
        for mine, theirs in zip(live.modalities, loaded.policy.modalities, strict=True):
            assert torch.equal(mine.features(td), theirs.features(td))
        td = env.step(td.set("action", a)).get("next").clone()


def test_pc_maze_agent_with_velocity_tiles_saves_and_loads(tmp_path):
    agent = {**RECOMMENDED, "ovf_storage": "sparse"}  # the smaller layout, saved and loaded
    live, env, td, folder = train_and_save(tmp_path, "neoRL PC", {"modality": "pc",
                                                                  "agent": agent})
    loaded = load_agent(folder)
    assert [len(m.extra_maps) for m in loaded.policy.modalities] == [1]
    assert loaded.policy.exploration_bonus == 0.1
    pooled = set(live.pooled_state_keys())  # the sparse layers' pools
    assert pooled
    for name, value in live.state_dict().items():
        if name != "_extra_state":
            got = loaded.policy.state_dict()[name]
            if name in pooled:  # the loaded pool is as long as its longest run's rows
                value = value[:, : got.shape[1]]
            assert torch.equal(got, value), name
    assert_acts_alike(live, loaded, env, td)


def test_latent_save_load_acts_as_the_live_agent(trained_latent):
    live, env, td, folder = trained_latent
    loaded = load_agent(folder)
    assert loaded.task == "watermaze" and loaded.config["encoder"]["latent_dim"] > 0
    pooled = set(live.pooled_state_keys())  # sparse layers' pools (none with auto: dense)
    for name, value in live.state_dict().items():
        if name != "_extra_state":
            got = loaded.policy.state_dict()[name]
            if name in pooled:  # the loaded pool is as long as its longest run's rows
                value = value[:, : got.shape[1]]
            assert torch.equal(got, value), name
    for mine, theirs in zip(live.modalities, loaded.policy.modalities, strict=True):
        assert torch.equal(mine.navigation_map.lo, theirs.navigation_map.lo)
        assert torch.equal(mine.navigation_map.hi, theirs.navigation_map.hi)
        for a, b in zip(mine.encoder.state_dict().values(),
                        theirs.encoder.state_dict().values(), strict=True):
            assert torch.equal(a, b)
    assert [len(m.extra_maps) for m in loaded.policy.modalities] == [1, 1]
    assert_acts_alike(live, loaded, env, td)


def test_eval_and_watch_run_a_saved_latent_agent(trained_latent, tmp_path, capsys):
    from neorl_torch.playback.evaluate import evaluate
    from neorl_torch.playback.video import count_frames

    _, _, _, folder = trained_latent
    for learning in (False, True):
        agent = load_agent(folder)
        before = {k: v.clone() for k, v in agent.policy.state_dict().items()
                  if k.startswith("layers.")}
        result = evaluate(agent, minutes=0.02, seed=3, learning=learning)
        assert result.red_per_s.sum() == 0  # the maze has no red: green counts the reaches
        moved = [k for k, v in before.items() if not torch.equal(agent.policy.state_dict()[k], v)]
        assert bool(moved) == learning, (learning, moved)
    assert main(["eval", str(folder), "--minutes", "0.02", "--no-learning"]) == 0
    line = capsys.readouterr().out
    assert re.search(r"neoRL latent \(neorl, 2 runs\).*not learning.*R/s", line), line
    out = tmp_path / "latent.gif"
    assert main(["watch", str(folder), "--run", "1", "--out", str(out), "--seconds", "0.4",
                 "--fps", "5", "--grid", "8"]) == 0
    assert count_frames(out) == 2
