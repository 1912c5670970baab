"""Latent-space NRES: calibration, frozen bounds, PC equivalence, anticipated reward, errors."""

import re

import pytest
import torch
from tensordict import TensorDict
from torch import nn

from neorl_torch import keys
from neorl_torch.agent.policy import NeoRLAgent
from neorl_torch.envs.torchrl_env import WaterWorldTorchEnv
from neorl_torch.nres.latent import CoordinateEncoder, LatentModality, latent_modalities
from neorl_torch.nres.modalities import PlaceCells


def _state(points, reset=None):
    B = points.shape[0]
    return TensorDict(
        {"obs": points, keys.BOARD_RESET: torch.zeros(B, dtype=torch.bool) if reset is None
         else reset},
        batch_size=[B],
    )


def test_calibration_sets_robust_quantile_bounds_and_freezes_them():
    points = torch.cat([torch.rand(1000, 2) * 10, torch.tensor([[1e6, -1e6]])])  # one outlier
    latent = LatentModality(CoordinateEncoder(), observation_key="obs", quantiles=(0.0, 0.99))
    tile_map = latent.calibrate(points)
    assert tile_map.hi[0] < 11  # the outlier does not stretch the range
    before = (tile_map.lo.clone(), tile_map.hi.clone())
    with pytest.raises(ValueError, match="tile bounds are frozen"):
        latent.calibrate(points * 3)
    assert torch.equal(latent.navigation_map.lo, before[0])
    assert torch.equal(latent.navigation_map.hi, before[1])


def test_latent_point_outside_the_calibrated_range_lands_in_a_border_tile():
    latent = LatentModality(CoordinateEncoder(), observation_key="obs", resolutions=(4,))
    latent.calibrate(torch.rand(500, 2))
    far = latent.features(_state(torch.tensor([[50.0, -50.0], [-9.0, 9.0]])))
    # N=4: x beyond hi -> column 3, y below lo -> row 0: tile 3; the other: column 0, row 3: 12.
    assert far[:, 0, 0].tolist() == [3, 12]


def test_pairs_of_dimensions_map_to_the_right_features():
    codes = torch.tensor([[0.1, 0.9, 0.6, 0.2]])
    a, b = latent_modalities(CoordinateEncoder(), [(0, 1), (3, 2)], observation_key="obs",
                             resolutions=(2,), bounds=((0, 0), (1, 1)))
    assert (a.name, b.name) == ("latent_0_1", "latent_3_2")
    # (0.1, 0.9): column 0, row 1 -> 2; (0.2, 0.6): column 0, row 1 -> 2 as well; (0.9, 0.1) -> 1.
    assert a.features(_state(codes)).item() == 2
    assert b.features(_state(codes)).item() == 2
    c = LatentModality(CoordinateEncoder(), (1, 0), observation_key="obs", resolutions=(2,),
                       bounds=((0, 0), (1, 1)))
    assert c.features(_state(codes)).item() == 1


def test_identity_encoder_on_world_coordinates_reproduces_place_cell_features():
    env = WaterWorldTorchEnv(3, seed=5)
    rollout = env.rollout(60, break_when_any_done=False)
    latent = LatentModality(CoordinateEncoder(), observation_key=keys.AGENT_POSITION,
                            bounds=((0.0, 0.0), (250.0, 250.0)))
    place = PlaceCells()
    assert torch.equal(latent.features(rollout), place.features(rollout))
    lat_next, lat_valid = latent.next_features(rollout, rollout.get("next"))
    pc_next, pc_valid = place.next_features(rollout, rollout.get("next"))
    assert torch.equal(lat_next, pc_next) and torch.equal(lat_valid, pc_valid)


def test_identity_encoder_with_velocity_tiles_reproduces_place_cells_with_them():
    env = WaterWorldTorchEnv(3, seed=5)
    rollout = env.rollout(60, break_when_any_done=False)
    uncalibrated = LatentModality(CoordinateEncoder(), observation_key=keys.AGENT_POSITION,
                                  velocity_tiles=3)
    assert uncalibrated.extra_maps == () and keys.AGENT_VELOCITY in uncalibrated.in_keys
    uncalibrated.calibrate(torch.tensor([[0.0, 0.0], [250.0, 250.0]]))
    assert len(uncalibrated.extra_maps) == 1  # crossed with the tiles once their bounds are fixed
    latent = LatentModality(CoordinateEncoder(), observation_key=keys.AGENT_POSITION,
                            bounds=((0.0, 0.0), (250.0, 250.0)), velocity_tiles=3)
    place = PlaceCells(velocity_tiles=3)
    assert torch.equal(latent.features(rollout), place.features(rollout))
    lat_next, lat_valid = latent.next_features(rollout, rollout.get("next"))
    pc_next, pc_valid = place.next_features(rollout, rollout.get("next"))
    assert torch.equal(lat_next, pc_next) and torch.equal(lat_valid, pc_valid)


class _Recorder(nn.Module):
    """Records the device and grad mode of its inputs; a linear map with trainable weights."""

    def __init__(self):
        super().__init__()
        self.linear = nn.Linear(2, 3)
        self.seen = []

    def forward(self, x):
        self.seen.append((x.device, torch.is_grad_enabled()))
        return self.linear(x)


def test_encoder_runs_without_grad_on_its_device_and_is_not_trained():
    encoder = _Recorder()
    weights = encoder.linear.weight.clone()
    latent = LatentModality(encoder, observation_key="obs")
    latent.calibrate(torch.rand(64, 2))
    agent = NeoRLAgent([latent], num_runs=2)
    env_like = _state(torch.rand(2, 2))
    agent(env_like)
    device = next(encoder.parameters()).device
    assert all(d == device and not grad for d, grad in encoder.seen)
    assert not any(p.requires_grad for p in encoder.parameters())
    assert torch.equal(encoder.linear.weight, weights)


@pytest.mark.parametrize(
    ("kwargs", "encoder", "message"),
    [
        ({"dims": (0, 5)}, CoordinateEncoder(), "dims=(0, 5) is out of range for a latent of"),
        ({"dims": (1, 1)}, CoordinateEncoder(), "dims must be two distinct non-negative integers"),
        ({"latent_width": 3}, CoordinateEncoder(), "latent width must be 3, the encoder gave 2"),
    ],
)
def test_bad_latent_setups_give_clear_errors(kwargs, encoder, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        LatentModality(encoder, observation_key="obs", **kwargs).calibrate(torch.rand(8, 2))


def test_non_finite_latent_is_rejected():
    class NaNEncoder(nn.Module):
        def forward(self, x):
            return torch.full((x.shape[0], 2), float("nan"))

    latent = LatentModality(NaNEncoder(), observation_key="obs")
    with pytest.raises(ValueError, match="non-finite latent"):
        latent.calibrate(torch.rand(8, 2))


def test_latent_modality_needs_calibration_before_use():
    latent = LatentModality(CoordinateEncoder(), observation_key="obs")
    with pytest.raises(ValueError, match=re.escape("call calibrate(observations) or pass bounds")):
        latent.features(_state(torch.rand(2, 2)))


def test_anticipated_reward_map_converges_to_the_true_reward_of_tiles():
    # A deterministic world: points on a 4 x 4 grid in [0, 1]^2 (one per tile at N=4), visited
    # in turn; arriving in a tile pays that tile's reward, tile k pays k / 10.
    latent = LatentModality(CoordinateEncoder(), observation_key="obs", resolutions=(4,),
                            bounds=((0, 0), (1, 1)))
    agent = NeoRLAgent([latent], num_runs=1, alpha=0.1)
    centres = latent.navigation_map.tile_centres().float()  # [16, 2]
    order = torch.arange(16).repeat(5)  # every tile 5 times
    T = order.numel() - 1
    here, there = centres[order[:-1]], centres[order[1:]]
    reward = (order[1:].float() / 10).view(1, T, 1)
    batch = TensorDict(
        {
            "obs": here.view(1, T, 2),
            keys.ACTION: torch.zeros(1, T, dtype=torch.long),
            keys.BOARD_RESET: torch.zeros(1, T, dtype=torch.bool),
            "next": TensorDict(
                {"obs": there.view(1, T, 2), keys.REWARD: reward,
                 keys.BOARD_RESET: torch.zeros(1, T, dtype=torch.bool)},
                batch_size=[1, T],
            ),
        },
        batch_size=[1, T],
    )
    agent.learn(batch)
    anticipated = agent.anticipated_reward(latent.name)[0]
    torch.testing.assert_close(anticipated, torch.arange(16) / 10.0)
