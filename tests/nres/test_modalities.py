"""Modalities: world states -> navigation points, features, desire (docs/design.md, "Modalities
and streams", "Behaviour from desire")."""

from __future__ import annotations

import re

import pytest
import torch
from tensordict import TensorDict

from neorl_torch import keys
from neorl_torch.envs import KIND_GREEN, KIND_RED
from neorl_torch.envs.torchrl_env import WaterWorldTorchEnv
from neorl_torch.nres.modalities import ObjectVectorCells, PlaceCells
from neorl_torch.nres.tile_map import MultiResolutionMap

W = 250.0  # world size (px)


def make_state(agent, creeps, kinds, velocity=None, caught=None, contact=None, board_reset=None):
    """A hand-made world state [R] with C creeps; events default to "nothing happened"."""
    agent = torch.tensor(agent, dtype=torch.float32)
    creeps = torch.tensor(creeps, dtype=torch.float32)
    R, C = creeps.shape[:2]
    return TensorDict(
        {
            keys.AGENT_POSITION: agent,
            keys.AGENT_VELOCITY: torch.zeros(R, 2) if velocity is None
            else torch.tensor(velocity, dtype=torch.float32),
            keys.CREEP_POSITION: creeps,
            keys.CREEP_VELOCITY: torch.zeros(R, C, 2),
            keys.CREEP_KIND: torch.tensor(kinds, dtype=torch.long),
            keys.CAUGHT: torch.zeros(R, C, dtype=torch.bool) if caught is None
            else torch.tensor(caught),
            keys.CONTACT_POSITION: creeps.clone() if contact is None
            else torch.tensor(contact, dtype=torch.float32),
            keys.BOARD_RESET: torch.zeros(R, dtype=torch.bool) if board_reset is None
            else torch.tensor(board_reset),
        },
        batch_size=[R],
    )


def dense_desire(tiles: torch.Tensor, desire: torch.Tensor, num_features: int) -> torch.Tensor:
    """Sum (tile, desire) pairs [R, S, D] into a desire per tile [R, S, F]."""
    dense = torch.zeros(*tiles.shape[:-1], num_features, dtype=torch.float64)
    return dense.scatter_add_(-1, tiles, desire.to(torch.float64))


def tile(x: float, y: float, n: int, lo: float, hi: float) -> int:
    """Tile of an interior point, by the spec's formula."""
    ix, iy = int((x - lo) / (hi - lo) * n), int((y - lo) / (hi - lo) * n)
    return iy * n + ix


# ---------------------------------------------------------------------------------------------
# Place cells
# ---------------------------------------------------------------------------------------------


def test_place_cells_stream_is_the_agent_position():
    pc = PlaceCells(W, resolutions=(2, 5))
    state = make_state([[30.0, 200.0], [130.0, 10.0]], [[[1.0, 1.0]], [[2.0, 2.0]]], [[0], [1]])
    assert pc.num_streams == 1
    torch.testing.assert_close(pc.navigation_points(state), state[keys.AGENT_POSITION][:, None])


def test_place_cell_features_are_the_agent_tiles_of_every_resolution():
    pc = PlaceCells(W, resolutions=(2, 5))
    state = make_state([[30.0, 200.0], [130.0, 10.0]], [[[1.0, 1.0]], [[2.0, 2.0]]], [[0], [1]])
    # (30, 200): N=2 -> (0, 1) = 2; N=5 -> (0, 4) = 20, after the 4 features of N=2.
    # (130, 10): N=2 -> (1, 0) = 1; N=5 -> (2, 0) = 2.
    assert pc.features(state).tolist() == [[[2, 4 + 20]], [[1, 4 + 2]]]


def test_place_cells_next_features_use_the_next_agent_position():
    pc = PlaceCells(W, resolutions=(2, 5))
    state = make_state([[30.0, 200.0]], [[[1.0, 1.0]]], [[0]])
    after = make_state([[140.0, 60.0]], [[[1.0, 1.0]]], [[0]])
    phi, valid = pc.next_features(state, after)
    assert phi.tolist() == [[[1, 4 + 1 * 5 + 2]]]
    assert valid.tolist() == [[True]]


def test_place_cells_board_reset_makes_the_transition_invalid():
    pc = PlaceCells(W, resolutions=(2, 5))
    state = make_state([[30.0, 200.0]] * 2, [[[1.0, 1.0]]] * 2, [[0]] * 2)
    after = make_state([[125.0, 125.0]] * 2, [[[1.0, 1.0]]] * 2, [[0]] * 2,
                       board_reset=[True, False])
    _, valid = pc.next_features(state, after)
    assert valid.tolist() == [[False], [True]]


def test_place_cell_desire_puts_each_creeps_kind_desire_on_its_tiles():
    resolutions = (2, 3, 5)
    pc = PlaceCells(W, resolutions=resolutions)
    creeps = [[[30.0, 40.0], [205.0, 60.0], [35.0, 45.0]],
              [[110.0, 230.0], [60.0, 190.0], [5.0, 5.0]]]
    kinds = [[KIND_GREEN, KIND_RED, KIND_GREEN], [KIND_RED, KIND_RED, KIND_GREEN]]
    desire_by_kind = torch.tensor([[1.0, -1.0], [0.5, 2.0]])  # per run: (green, red)
    tiles, desire = pc.desire(make_state([[125.0, 125.0]] * 2, creeps, kinds), desire_by_kind)
    assert tiles.shape[:2] == desire.shape[:2] == (2, 1)
    got = dense_desire(tiles, desire, pc.navigation_map.num_features)
    expected = torch.zeros(2, 1, pc.navigation_map.num_features, dtype=torch.float64)
    for r in range(2):
        for (x, y), kind in zip(creeps[r], kinds[r], strict=True):
            offset = 0
            for n in resolutions:
                expected[r, 0, offset + tile(x, y, n, 0.0, W)] += desire_by_kind[r, kind]
                offset += n * n
    torch.testing.assert_close(got, expected)
    # Two greens of run 0 share their N=2, N=3 and N=5 tiles: their desires add up.
    assert got[0, 0, 0] == 2.0


def test_place_cell_desire_of_a_creep_on_a_tile_edge_is_split_between_both_tiles():
    pc = PlaceCells(W, resolutions=(2, 3))
    # x = 125 is the line between the two columns of N=2; at N=3 the creep is inside a tile.
    state = make_state([[10.0, 10.0]], [[[125.0, 60.0]]], [[KIND_GREEN]])
    tiles, desire = pc.desire(state, torch.tensor([[1.0, -1.0]]))
    got = dense_desire(tiles, desire, pc.navigation_map.num_features)[0, 0]
    expected = torch.zeros(13, dtype=torch.float64)
    expected[[0, 1]] = 0.5
    expected[4 + tile(125.0, 60.0, 3, 0.0, W)] = 1.0
    torch.testing.assert_close(got, expected)


def test_desire_is_zero_when_nothing_is_desired():
    pc = PlaceCells(W, resolutions=(2, 3))
    ovc = ObjectVectorCells(W, num_creeps=2, resolutions=(2, 3))
    state = make_state([[10.0, 10.0]], [[[60.0, 60.0], [190.0, 30.0]]], [[0, 1]])
    for m in (pc, ovc):
        _, desire = m.desire(state, torch.zeros(1, 2))
        assert (desire == 0).all(), m.name


# ---------------------------------------------------------------------------------------------
# Object vector cells
# ---------------------------------------------------------------------------------------------


def test_object_vector_streams_are_agent_minus_each_creep():
    ovc = ObjectVectorCells(W, num_creeps=2, resolutions=(2, 5))
    state = make_state([[100.0, 100.0]], [[[140.0, 60.0], [20.0, 230.0]]], [[0, 1]])
    assert ovc.num_streams == 2
    torch.testing.assert_close(ovc.navigation_points(state),
                               torch.tensor([[[-40.0, 40.0], [80.0, -130.0]]]))
    # In [-250, 250]^2: (-40, 40) -> N=2 (0, 1) = 2, N=5 (2, 2) = 12;
    # (80, -130) -> N=2 (1, 0) = 1, N=5 (3, 1) = 8.
    assert ovc.features(state).tolist() == [[[2, 4 + 12], [1, 4 + 8]]]


def test_object_vector_next_point_of_a_caught_creep_uses_its_contact_position():
    ovc = ObjectVectorCells(W, num_creeps=2, resolutions=(2, 5))
    state = make_state([[100.0, 100.0]], [[[110.0, 100.0], [20.0, 230.0]]], [[0, 1]])
    # Creep 0 was caught at (110, 100) and respawned at (200, 30); creep 1 moved to (22, 228).
    after = make_state([[98.75, 100.0]], [[[200.0, 30.0], [22.0, 228.0]]], [[1, 1]],
                       caught=[[True, False]], contact=[[[110.0, 100.0], [20.0, 230.0]]])
    points, valid = ovc.next_navigation_points(state, after)
    torch.testing.assert_close(points, torch.tensor([[[-11.25, 0.0], [76.75, -128.0]]]))
    assert valid.tolist() == [[True, True]]
    phi, _ = ovc.next_features(state, after)
    torch.testing.assert_close(phi, ovc.navigation_map.indices(points))


def test_object_vector_board_reset_makes_every_stream_invalid():
    ovc = ObjectVectorCells(W, num_creeps=3, resolutions=(2, 5))
    creeps = [[[110.0, 100.0], [20.0, 230.0], [60.0, 60.0]]] * 2
    state = make_state([[100.0, 100.0]] * 2, creeps, [[0, 1, 1]] * 2)
    after = make_state([[125.0, 125.0]] * 2, creeps, [[0, 1, 1]] * 2, board_reset=[False, True])
    _, valid = ovc.next_features(state, after)
    assert valid.tolist() == [[True, True, True], [False, False, False]]


@pytest.mark.parametrize("resolutions", [(2, 3, 5, 7, 11, 13), (4, 6, 9)])
def test_object_vector_desire_lies_on_the_origin_tiles_with_the_creeps_kind_desire(resolutions):
    ovc = ObjectVectorCells(W, num_creeps=3, resolutions=resolutions)
    state = make_state([[100.0, 100.0]], [[[110.0, 100.0], [20.0, 230.0], [60.0, 60.0]]],
                       [[KIND_GREEN, KIND_RED, KIND_RED]])
    tiles, desire = ovc.desire(state, torch.tensor([[1.0, -0.5]]))
    got = dense_desire(tiles, desire, ovc.navigation_map.num_features)[0]  # [S, F]
    origin = torch.zeros(ovc.navigation_map.num_features, dtype=torch.float64)
    offset = 0
    for n in resolutions:
        block = origin[offset : offset + n * n].view(n, n)
        if n % 2:
            block[n // 2, n // 2] = 1.0  # the centre tile
        else:
            block[n // 2 - 1 : n // 2 + 1, n // 2 - 1 : n // 2 + 1] = 0.25  # the 2 x 2 around it
        offset += n * n
    torch.testing.assert_close(got, torch.stack([origin, -0.5 * origin, -0.5 * origin]))


# ---------------------------------------------------------------------------------------------
# Velocity maps (speed cells)
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("modality", ["pc", "ovc"])
def test_velocity_map_appends_the_agent_velocity_features_to_every_stream(modality):
    kwargs = dict(resolutions=(2, 5), velocity_resolutions=(3, 4), velocity_range=100.0)
    m = PlaceCells(W, **kwargs) if modality == "pc" else ObjectVectorCells(W, 2, **kwargs)
    plain = (PlaceCells(W, resolutions=(2, 5)) if modality == "pc"
             else ObjectVectorCells(W, 2, resolutions=(2, 5)))
    assert len(m.extra_maps) == 1
    state = make_state([[30.0, 200.0]], [[[140.0, 60.0], [20.0, 230.0]]], [[0, 1]],
                       velocity=[[30.0, -80.0]])
    after = make_state([[31.0, 198.0]], [[[140.0, 60.0], [20.0, 230.0]]], [[0, 1]],
                       velocity=[[-90.0, 55.0]])
    phi = m.features(state)
    S = m.num_streams
    assert phi.shape == (1, S, 4)
    # Navigation features are unchanged; the velocity map's features follow them (29 = 4 + 25).
    torch.testing.assert_close(phi[..., :2], plain.features(state))
    # (30, -80) in [-100, 100]^2: N=3 -> (1, 0) = 1; N=4 -> (2, 0) = 2, after N=3's 9 features.
    assert phi[..., 2:].tolist() == [[[29 + 1, 29 + 9 + 2]] * S]
    # x' reads the next state's velocity, (-90, 55): N=3 -> (0, 2) = 6; N=4 -> (0, 3) = 12.
    next_phi, _ = m.next_features(state, after)
    assert next_phi[..., 2:].tolist() == [[[29 + 6, 29 + 9 + 12]] * S]


def test_bad_velocity_range_raises():
    with pytest.raises(ValueError, match=re.escape("velocity_range must be > 0 (px/s), got 0.0")):
        PlaceCells(W, velocity_resolutions=(2,), velocity_range=0.0)


# ---------------------------------------------------------------------------------------------
# On real tensordicts from the torchrl env
# ---------------------------------------------------------------------------------------------


def test_modalities_read_only_their_in_keys_of_a_rollout():
    env = WaterWorldTorchEnv(2, seed=0)
    rollout = env.rollout(20, break_when_any_done=False)  # [R=2, T=20], random actions
    pc, ovc = PlaceCells(), ObjectVectorCells()
    for m in (pc, ovc):
        state = rollout.select(*m.in_keys)
        after = rollout.get(keys.NEXT).select(*m.in_keys)
        phi = m.features(state)
        next_phi, valid = m.next_features(state, after)
        assert phi.shape == next_phi.shape == (2, 20, m.num_streams, 6)
        assert valid.shape == (2, 20, m.num_streams)
        # Step t + 1 starts where step t's transition ended, except for an OVC stream whose
        # creep was caught: its x' is at the contact, its next x at the respawned creep.
        same = torch.ones(2, 19, m.num_streams, dtype=torch.bool)
        if m is ovc:
            same = ~rollout[keys.NEXT, keys.CAUGHT][:, :-1]
        torch.testing.assert_close(phi[:, 1:][same], next_phi[:, :-1][same], rtol=0, atol=0)
    torch.testing.assert_close(
        pc.navigation_points(rollout), rollout[keys.AGENT_POSITION].unsqueeze(-2)
    )
    torch.testing.assert_close(
        ovc.navigation_points(rollout),
        rollout[keys.AGENT_POSITION].unsqueeze(-2) - rollout[keys.CREEP_POSITION],
    )


def test_caught_creep_in_the_env_ends_its_stream_at_the_contact_position():
    env = WaterWorldTorchEnv(1, seed=0)
    td = env.reset()
    engine = env.engine
    engine.set_agent(0, (100.0, 100.0))
    engine.set_creep(0, 0, (110.0, 100.0), kind=KIND_GREEN)  # within 2 r: caught this step
    engine.set_creep(0, 1, (200.0, 200.0), kind=KIND_GREEN)  # a green remains: no board reset
    engine.set_creep(0, 2, (40.0, 210.0), kind=KIND_RED)
    td[keys.ACTION] = torch.tensor([3])  # W
    after = env.step(td)[keys.NEXT]
    assert after[keys.CAUGHT].tolist() == [[True, False, False]]
    ovc = ObjectVectorCells()
    points, valid = ovc.next_navigation_points(td, after)
    agent = after[keys.AGENT_POSITION][0]
    torch.testing.assert_close(points[0, 0], agent - torch.tensor([110.0, 100.0]))
    # The respawned creep is elsewhere: learning towards it would be the forbidden jump.
    assert not torch.allclose(points[0, 0], agent - after[keys.CREEP_POSITION][0, 0])
    torch.testing.assert_close(points[0, 1:], agent - after[keys.CREEP_POSITION][0, 1:])
    assert valid.tolist() == [[True, True, True]]


def test_board_reset_in_the_env_invalidates_every_stream():
    env = WaterWorldTorchEnv(1, seed=0)
    td = env.reset()
    for slot, where in enumerate([(200.0, 40.0), (40.0, 200.0), (210.0, 210.0)]):
        env.engine.set_creep(0, slot, where, kind=KIND_RED)  # no green left: the board resets
    td[keys.ACTION] = torch.tensor([0])
    after = env.step(td)[keys.NEXT]
    assert after[keys.BOARD_RESET].tolist() == [True]
    for m in (PlaceCells(), ObjectVectorCells()):
        _, valid = m.next_features(td, after)
        assert not valid.any(), m.name


def test_velocity_map_reads_the_env_agent_velocity():
    env = WaterWorldTorchEnv(1, seed=0)
    td = env.reset()
    td[keys.ACTION] = torch.tensor([2])  # E: the agent gains +x velocity
    after = env.step(td)[keys.NEXT]
    pc = PlaceCells(velocity_resolutions=(2, 3, 5, 7, 11, 13), velocity_range=500.0)
    speed_map = MultiResolutionMap((2, 3, 5, 7, 11, 13), -500.0, 500.0)
    phi = pc.features(after)
    expected = speed_map.indices(after[keys.AGENT_VELOCITY])[0] + 377  # after the 377 PC features
    torch.testing.assert_close(phi[0, 0, 6:], expected)
    assert after[keys.AGENT_VELOCITY][0, 0] > 0


# Conjunctive position x velocity map (option velocity_tiles)
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("modality", ["pc", "ovc"])
def test_velocity_tiles_add_a_conjunctive_map_that_tells_rest_from_speed(modality):
    kwargs = dict(resolutions=(2, 5), velocity_tiles=3, velocity_range=90.0)
    m = PlaceCells(W, **kwargs) if modality == "pc" else ObjectVectorCells(W, 2, **kwargs)
    plain = (PlaceCells(W, resolutions=(2, 5)) if modality == "pc"
             else ObjectVectorCells(W, 2, resolutions=(2, 5)))
    creeps, kinds = [[[140.0, 60.0], [20.0, 230.0]]], [[0, 1]]
    at_rest = make_state([[30.0, 200.0]], creeps, kinds, velocity=[[0.0, 0.0]])
    fast = make_state([[30.0, 200.0]], creeps, kinds, velocity=[[80.0, -80.0]])
    phi_rest, phi_fast = m.features(at_rest), m.features(fast)
    assert phi_rest.shape == (1, m.num_streams, 4)
    # The navigation features (the OVF targets) do not see the velocity ...
    torch.testing.assert_close(phi_rest[..., :2], plain.features(at_rest))
    torch.testing.assert_close(phi_fast[..., :2], plain.features(at_rest))
    # ... the conjunctive ones do: local tile * 9 + velocity tile, after the 29 position features.
    # At rest the velocity tile is the centre (1, 1) = 4; at (80, -80) it is (2, 0) = 2.
    local = phi_rest[..., :2] - torch.tensor([0, 4])
    offsets = torch.tensor([29, 29 + 4 * 9])
    assert torch.equal(phi_rest[..., 2:], local * 9 + 4 + offsets)
    assert torch.equal(phi_fast[..., 2:], local * 9 + 2 + offsets)
    assert m.extra_maps[0].num_features == (4 + 25) * 9


def test_velocity_tiles_read_the_velocity_where_the_step_arrived_before_a_restart():
    m = PlaceCells(W, resolutions=(2,), velocity_tiles=3, velocity_range=90.0,
                   desire_source="anticipated")
    state = make_state([[30.0, 200.0]], [[[0.0, 0.0]]], [[0]])
    after = make_state([[12.0, 12.0]], [[[0.0, 0.0]]], [[0]], board_reset=[True])
    after.set(keys.PRE_RESET, TensorDict({
        keys.AGENT_POSITION: torch.tensor([[200.0, 40.0]]),
        keys.AGENT_VELOCITY: torch.tensor([[-80.0, 0.0]]),
    }, batch_size=[1]))
    next_phi, valid = m.next_features(state, after)
    assert valid.tolist() == [[True]]
    # Arrived at (200, 40): N2 tile 1; velocity (-80, 0): tile (0, 1) = 3; offset 4.
    assert next_phi.tolist() == [[[1, 4 + 1 * 9 + 3]]]


def test_bad_velocity_tiles_raise():
    message = "velocity_tiles must be an integer >= 1, got 0"
    with pytest.raises(ValueError, match=re.escape(message)):
        PlaceCells(W, velocity_tiles=0)
