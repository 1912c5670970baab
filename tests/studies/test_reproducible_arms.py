"""Every arm kind gives the same runs for a given seed, whatever ran before in
the process (study workers run chunks of other arms before, which move torch's, numpy's and
Python's global generators)."""

from __future__ import annotations

import random

import numpy as np
import pytest
import torch

from neorl_torch.envs.config import WaterWorldConfig
from neorl_torch.envs.maze_encoder import EncoderConfig, collect_frames, train_encoder
from neorl_torch.envs.watermaze import WaterMazeConfig
from neorl_torch.nres.latent import latent_modalities
from neorl_torch.studies.arms import run_chunk
from neorl_torch.studies.neorl_arm import _maze_parts, validate_neorl
from neorl_torch.train.chunks import ChunkRequest

#: A tiny encoder (about a second to train), as tests/envs/test_maze_encoder.py makes.
TINY = {"num_worlds": 2, "steps_per_world": 300, "frame_stride": 2, "eval_worlds": 1,
        "batch_size": 32, "channels": (8, 8), "decoder_hidden": 16}


@pytest.fixture(scope="module")
def encoder_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("encoder") / "encoder.pt"
    train_encoder(EncoderConfig(epochs=1, **TINY), path)
    return path


def _move_global_generators(seed: int) -> None:
    """What other chunks in the same worker do to the global generators before this one."""
    torch.manual_seed(seed)
    torch.rand(1 + seed)
    np.random.seed(seed)  # noqa: NPY002  (the legacy global generator is the point)
    random.seed(seed)


def _latent_params(encoder_path) -> dict:
    return {"modality": "latent", "encoder": str(encoder_path), "desire_after_minutes": 0.02,
            "calibration_steps": 100}


def test_latent_tiles_are_calibrated_the_same_whatever_ran_before(encoder_path):
    params = _latent_params(encoder_path)
    request = ChunkRequest(arm="L", kind="neorl", params=params, run_ids=[0, 1], seed=31,
                           minutes=0.05, world=WaterMazeConfig(), task="watermaze")
    agent_config = validate_neorl(params, "L", "watermaze")
    bounds = []
    for seed in (1, 2):
        _move_global_generators(seed)
        _, agents = _maze_parts(request, agent_config, request.seed)
        maps = [m.navigation_map for m in agents.modalities]
        bounds.append([(m.lo.tolist(), m.hi.tolist()) for m in maps])
    assert bounds[0] == bounds[1]


def test_a_frame_gets_the_same_latent_alone_as_in_a_batch(encoder_path):
    from neorl_torch.envs.maze_encoder import load_encoder

    encoder, _ = load_encoder(encoder_path)
    modality = latent_modalities(encoder, [[0, 1]], observation_key="pixels")[0]
    frames = torch.from_numpy(collect_frames(WaterMazeConfig(), 2, 20, 1, seed=4)[0])
    together = modality.encode(frames, 1)
    for i in (0, 7, 39):
        alone = modality.encode(frames[i : i + 1].clone(), 1)
        assert torch.equal(alone[0], together[i])


ARMS = {
    "neorl": ("neorl", {}, "waterworld"),
    "neorl-maze-pc": ("neorl", {"modality": "pc", "desire_after_minutes": 0.02}, "watermaze"),
    "neorl-maze-latent": ("neorl", None, "watermaze"),
    "dqn": ("dqn", {"learning_starts": 50, "batch_size": 16}, "waterworld"),
    "linear-q": ("linear-q", {}, "waterworld"),
    "random": ("random", {}, "waterworld"),
    "chase": ("chase", {}, "waterworld"),
}


@pytest.mark.parametrize("arm", list(ARMS))
def test_an_arm_gives_the_same_runs_whatever_ran_before(arm, encoder_path):
    kind, params, task = ARMS[arm]
    if params is None:
        params = _latent_params(encoder_path)
    world = WaterMazeConfig() if task == "watermaze" else WaterWorldConfig()
    results = []
    for seed in (1, 2):
        _move_global_generators(seed)
        request = ChunkRequest(arm=arm, kind=kind, params=params, run_ids=[0, 2], seed=31,
                               minutes=0.05, world=world, task=task)
        results.append(run_chunk(request))
    a, b = results
    np.testing.assert_array_equal(a.rewards, b.rewards)
    for name in ("green", "red"):
        if getattr(a, name) is not None:
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.metrics.keys() == b.metrics.keys()
    for name in a.metrics:
        np.testing.assert_array_equal(a.metrics[name], b.metrics[name])
