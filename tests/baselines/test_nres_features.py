"""The baselines' NRES input: the torch reference (NRESFeatures) and its one compiled definition.

Linear Q's lean loop reads it from the engine's states (``nres_features``), DQN's from flat
observations (``nres_sparse``); both call the same ``_nres_active``. Held here to hand-computed
indices and to the reference, with one OVC block per creep slot and with one shared block.
"""

import numpy as np
import pytest
import torch

from neorl_torch.baselines import _lean_arm_kernels as kernels
from neorl_torch.baselines.nres_features import NRESFeatures
from neorl_torch.envs import WaterWorldConfig, WaterWorldEngine
from neorl_torch.envs.engine import KIND_GREEN

WORLD = WaterWorldConfig()  # 250 px, 3 creeps; resolutions 2, 3, 5, 7, 11, 13 (377 features)


def _sparse(features, obs):
    """The compiled input of flat observations [N, 4 + 5C]: (index, value) [N, n]."""
    n = features.num_active
    index = np.empty((obs.shape[0], n), np.int64)
    value = np.empty((obs.shape[0], n), np.float32)
    kernels.nres_sparse(obs, *features.kernel_tables(), index, value)
    return index, value


def test_hand_computed_indices_of_one_observation():
    # Agent at the corner (0, 0): tile 0 of every PC resolution, i.e. each resolution's first
    # feature (offsets 0, 4, 13, 38, 87, 208). Creep 0 (green) on the agent: agent - creep = 0,
    # the middle of the OVC box [-250, 250]^2, tile (N // 2, N // 2) of resolution N. Creep 1
    # (red) at (250, 250): agent - creep = (-250, -250), the OVC box's corner, tile 0.
    offsets = np.array([0, 4, 13, 38, 87, 208])
    res = np.array([2, 3, 5, 7, 11, 13])
    obs = np.zeros((1, 4 + 5 * 3), np.float32)
    obs[0, 4:9] = [0, 0, 0, 0, 1]  # creep 0: x, y, vx, vy, sign
    obs[0, 9:14] = [250, 250, 0, 0, -1]
    obs[0, 14:19] = [0, 0, 0, 0, 1]
    index, value = _sparse(NRESFeatures(WORLD, share_ovc=False), obs)
    middle = res // 2 + (res // 2) * res + offsets
    np.testing.assert_array_equal(index[0, :6], offsets)
    np.testing.assert_array_equal(index[0, 6:12], 377 + middle)
    np.testing.assert_array_equal(index[0, 12:18], 2 * 377 + offsets)
    np.testing.assert_array_equal(index[0, 18:], 3 * 377 + middle)
    np.testing.assert_array_equal(value[0], [1] * 6 + [1] * 6 + [-1] * 6 + [1] * 6)
    shared, _ = _sparse(NRESFeatures(WORLD, share_ovc=True), obs)  # every creep on block 1
    np.testing.assert_array_equal(shared[0, 6:], np.concatenate([377 + middle, 377 + offsets,
                                                                 377 + middle]))


def _engine_states(steps=60, seed=5):
    engine = WaterWorldEngine(num_worlds=4, config=WORLD, seed=seed)
    engine.reset()
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        engine._step_compiled(rng.integers(0, 4, 4))
        yield engine


@pytest.mark.parametrize("share_ovc", [False, True])
def test_both_compiled_paths_give_the_references_features_to_the_bit(share_ovc):
    features = NRESFeatures(WORLD, share_ovc=share_ovc)
    tables = features.kernel_tables()
    n = features.num_active
    for engine in _engine_states():
        obs = engine.observation()  # [R, 4 + 5C] float32, the kind column signed
        ref_index, ref_value = features.from_observation(torch.from_numpy(obs))
        index, value = _sparse(features, obs)
        np.testing.assert_array_equal(index, ref_index.numpy())
        np.testing.assert_array_equal(value, ref_value.numpy())
        from_bodies = np.zeros((4, 1, n), np.int64), np.zeros((4, 1, n), np.float32)
        kernels.nres_features(engine._bodies, engine._origin, engine._creep_kind, KIND_GREEN,
                              *tables, 0, *from_bodies)
        np.testing.assert_array_equal(from_bodies[0][:, 0], index)
        np.testing.assert_array_equal(from_bodies[1][:, 0], value)
    assert index.max() < features.num_features
