"""Box-space NRES: tiles of a Box point by hand, region desire weights and mask, errors."""

import math

import pytest
import torch
from tensordict import TensorDict

from neorl_torch.agent.policy import NeoRLAgent
from neorl_torch.nres.box import BoxModality, bounds_of, region_weights

CAR = ("position", "velocity")
CAR_BOUNDS = ((-1.2, -0.07), (0.6, 0.07))


def _car(region=None, resolutions=(2, 3), **kwargs):
    return BoxModality(2, CAR, CAR_BOUNDS, region=region, names=CAR, resolutions=resolutions,
                       **kwargs)


def _state(obs):
    obs = torch.as_tensor(obs, dtype=torch.float32)
    return TensorDict({"observation": obs}, batch_size=obs.shape[:-1])


def test_tile_indices_of_a_box_point_by_hand():
    # (0.1, 0.035): unit (1.3 / 1.8, 0.105 / 0.14) = (0.722, 0.75).
    # N2: column 1, row 1 -> tile 3. N3: column 2, row 2 -> 8, after N2's 4 features -> 12.
    phi = _car().features(_state([[0.1, 0.035]]))
    assert phi.tolist() == [[[3, 12]]]
    # Dimensions swapped: x = velocity (column 1 at N2, 2 at N3), y = position (row 1, 2): same.
    swapped = BoxModality(2, ("velocity", "position"), ((-0.07, -1.2), (0.07, 0.6)), names=CAR,
                          resolutions=(2, 3))
    assert swapped.features(_state([[0.1, 0.035]])).tolist() == [[[3, 12]]]
    # (-1.0, -0.06): unit (0.111, 0.071): tile 0 at N2, tile 0 at N3 (feature 4).
    assert _car().features(_state([[-1.0, -0.06]])).tolist() == [[[0, 4]]]


def test_chosen_dimensions_of_a_wider_observation():
    names = ("a", "b", "c", "d")
    box = BoxModality(4, ("d", 1), ((0.0, 0.0), (1.0, 1.0)), names=names, resolutions=(2,))
    assert box.dims == (3, 1)
    # x = d = 0.9 (column 1), y = b = 0.2 (row 0) -> tile 1.
    assert box.features(_state([[0.7, 0.2, 0.6, 0.9]])).tolist() == [[[1]]]
    with pytest.raises(ValueError, match="observations have 3 dimensions"):
        box.features(_state([[0.7, 0.2, 0.6]]))


def test_region_weights_are_the_tiles_area_inside_by_hand():
    weights = _car({"position": [0.5, 0.6]}).navigation_map
    w = region_weights(weights, [0.5, -0.07], [0.6, 0.07])
    # N2: column 1 spans [-0.3, 0.6]: 0.1 / 0.9 of it is inside, in both rows (tiles 1, 3).
    assert w[:4].tolist() == pytest.approx([0, 1 / 9, 0, 1 / 9])
    # N3: column 2 spans [0, 0.6]: 1 / 6 inside (tiles 2, 5, 8 -> features 6, 9, 12).
    expected = [0.0] * 9
    for k in (2, 5, 8):
        expected[k] = 1 / 6
    assert w[4:].tolist() == pytest.approx(expected)


def test_region_desire_on_both_dimensions_and_the_region_mask():
    box = _car({"position": [-1.2, -0.3], "velocity": [0.0, 0.07]}, resolutions=(2,))
    tiles, desire = box.desire(_state([[0.0, 0.0]] * 2), torch.tensor([[2.0, 0.0], [0.5, 9.0]]))
    # Only N2 tile 2 (left column, upper row) lies wholly inside; desire scales with kind 0.
    assert tiles.tolist() == [[[2]], [[2]]]
    assert desire.tolist() == [[[2.0]], [[0.5]]]
    inside = box.in_region(torch.tensor([[-0.5, 0.01], [-0.5, -0.01], [0.0, 0.01]]))
    assert inside.tolist() == [True, False, False]
    box.set_region(None)
    assert box.desire(_state([[0.0, 0.0]]), torch.ones(1, 2))[0].numel() == 0
    assert not box.in_region(torch.tensor([[-0.5, 0.01]])).any()


@pytest.mark.parametrize(("region", "message"), [
    ({"speed": [0, 1]}, "unknown dimension 'speed'"),
    ({"position": [0.6, 0.5]}, r"needs lo < hi, got \[0.6, 0.5\]"),
    ({"position": [1.0, 2.0]}, "lies outside the map"),
    ({"position": "left"}, r"region\['position'\] must be \[lo, hi\]"),
    ({}, "region must map one or both"),
])
def test_bad_regions_name_the_problem(region, message):
    with pytest.raises(ValueError, match=message):
        _car(region)


def test_region_on_a_dimension_the_map_does_not_tile():
    box = BoxModality(3, (0, 1), ((0, 0), (1, 1)), resolutions=(2,))
    with pytest.raises(ValueError, match="which this map does not tile; it tiles"):
        box.set_region({"dim2": [0, 1]})
    with pytest.raises(ValueError, match="out of range for an observation of 3"):
        BoxModality(3, (0, 5), ((0, 0), (1, 1)))


def test_bounds_come_from_the_space_or_are_given():
    assert bounds_of([-1.2, -0.07], [0.6, 0.07], [1, 0]) == ([-0.07, -1.2], [0.07, 0.6])
    with pytest.raises(ValueError, match=r"'dim1' has bounds .*give them"):
        bounds_of([0.0, -math.inf], [1.0, math.inf], [0, 1])
    assert bounds_of([0.0, -math.inf], [1.0, math.inf], [0, 1], given={1: (-2, 2)}) == (
        [0.0, -2.0], [1.0, 2.0])


def test_velocity_dims_cross_the_tiles_scaled_to_their_bounds():
    names = ("x", "y", "u", "v")
    box = BoxModality(4, ("x", "y"), ((0, 0), (1, 1)), names=names, resolutions=(2,),
                      velocity_dims=("u", "v"), velocity_bounds=((-10, -2), (10, 2)),
                      velocity_tiles=2)
    # x, y = (0.9, 0.1): position tile 1; u = 5 -> 0.5 (column 1), v = -1 -> -0.5 (row 0):
    # velocity tile 1; conjunctive feature 1 * 4 + 1 = 5, after the 4 position features: 9.
    assert box.features(_state([[0.9, 0.1, 5.0, -1.0]])).tolist() == [[[1, 9]]]
    with pytest.raises(ValueError, match="velocity_dims need velocity_bounds"):
        BoxModality(4, ("x", "y"), ((0, 0), (1, 1)), names=names, velocity_dims=("u", "v"))


def test_switching_the_region_switches_the_greedy_action_at_once():
    # A 1-resolution 2 x 2 map: from tile 0, action 0 arrives in tile 1 (right), action 1 in
    # tile 2 (up). After learning both, desire on the right picks 0 and desire up picks 1.
    box = BoxModality(2, (0, 1), ((0, 0), (1, 1)), resolutions=(2,), region={0: [0.5, 1.0],
                                                                              1: [0.0, 0.5]})
    agent = NeoRLAgent([box], 1, num_actions=2, desire=(1.0, 0.0), epsilon=0.0, alpha=0.5)
    start, right, up = [[0.2, 0.2]], [[0.8, 0.2]], [[0.2, 0.8]]
    for action, arrival in ((0, right), (1, up)):
        batch = TensorDict({
            "observation": torch.tensor([start]), "action": torch.tensor([[action]]),
            "next": {"observation": torch.tensor([arrival])},
        }, batch_size=[1, 1])
        agent.learn(batch)
    assert agent(_state(start)).get("action").item() == 0
    box.set_region({0: [0.0, 0.5], 1: [0.5, 1.0]})
    assert agent(_state(start)).get("action").item() == 1
