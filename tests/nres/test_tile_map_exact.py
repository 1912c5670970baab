"""Tile maps at their edges: shapes, dtypes, devices, defaults, messages and the conjunctive map.

Written against the survivors of mutation testing (docs/reliability.md, "Mutation testing"):
every test here fails on at least one small planted bug the older tests let through.
"""

from __future__ import annotations

import math
import re
import warnings

import pytest
import torch

from neorl_torch.nres.tile_map import ConjunctiveMap, MultiResolutionMap, TileMap


def refused(call, message):
    with pytest.raises(ValueError, match="^" + re.escape(message) + "$"):
        call()


# ---------------------------------------------------------------------------------------------
# Messages, defaults, small helpers
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("points, got", [
    (torch.tensor([[1, 0]]), "Tensor torch.int64 shape (1, 2)"),
    (torch.zeros(4, 3), "Tensor torch.float32 shape (4, 3)"),
    ([[0.5, 0.5]], "list  shape ()"),
])
def test_a_refused_point_set_is_described_by_type_dtype_and_shape(points, got):
    refused(lambda: MultiResolutionMap((2,)).indices(points),
            f"points must be a float tensor of shape [..., 2], got {got}")


def test_a_tile_map_covers_the_unit_square_by_default():
    m = TileMap(4)
    assert m.lo.tolist() == [0.0, 0.0] and m.hi.tolist() == [1.0, 1.0]
    assert m.indices(torch.tensor([[0.3, 0.8], [0.99, 0.01]])).squeeze(-1).tolist() == [13, 3]


def test_a_stack_covers_the_unit_square_by_default_and_takes_one_resolution_as_an_int():
    m = MultiResolutionMap(3)
    assert m.resolutions == (3,) and m.num_features == 9
    assert m.lo.tolist() == [0.0, 0.0] and m.hi.tolist() == [1.0, 1.0]


def test_the_index_formula_runs_in_float64_from_the_bounds_as_given():
    # 0.1, 0.3, 0.7 and 1.3 are not float32 numbers: rounded to float32, the point 0.2 on the
    # middle line of N = 2 would fall below it (0.99999994), in float64 it is 1.0000000000000002.
    lo, hi = (0.1, 0.7), (0.3, 1.3)
    m = MultiResolutionMap((2, 3, 5, 7), lo, hi)
    assert m.lo.dtype == m.hi.dtype == torch.float64
    points = [(0.2, 1.0), (0.1 + 0.2 / 3, 0.7 + 0.6 / 5), (0.29, 0.71), (0.15, 1.2)]
    got = m.indices(torch.tensor(points, dtype=torch.float64)).tolist()
    offset, want = 0, [[] for _ in points]
    for n in m.resolutions:
        for row, point in zip(want, points, strict=True):
            i = [min(max(math.floor((point[a] - lo[a]) / (hi[a] - lo[a]) * n), 0), n - 1)
                 for a in (0, 1)]
            row.append(offset + i[1] * n + i[0])
        offset += n * n
    assert got == want
    assert got[0][0] == 1 + 2 * 1  # (i_x, i_y) = (1, 1) at N = 2


def test_tile_centres_are_exact_in_float64_and_warn_nothing():
    m = MultiResolutionMap((3, 7), (0.1, -1.0), (0.4, 2.0))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        centres = m.tile_centres()
    assert centres.dtype == torch.float64 and centres.shape == (9 + 49, 2)
    want = []
    for n in (3, 7):
        for iy in range(n):
            for ix in range(n):
                want.append([0.1 + (ix + 0.5) / n * (0.4 - 0.1), -1.0 + (iy + 0.5) / n * 3.0])
    torch.testing.assert_close(centres, torch.tensor(want, dtype=torch.float64), rtol=0,
                               atol=1e-15)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA GPU: the map's move to it")
def test_points_on_a_gpu_move_the_map_there_and_give_the_cpus_tiles():
    m = MultiResolutionMap((2, 3, 5), 0.0, 30.0)
    points = torch.tensor([[7.0, 22.0], [15.0, 4.0]], dtype=torch.float64)
    want = m.indices(points)
    got = m.indices(points.cuda())
    assert got.device.type == "cuda" and torch.equal(got.cpu(), want)


def test_each_feature_knows_its_resolution():
    assert MultiResolutionMap((2, 3)).resolution_of_feature().tolist() == [0] * 4 + [1] * 9


def test_moving_a_map_moves_every_table_it_reads():
    # The meta device stands in for a GPU (this machine has none): points on another device
    # than the map's move the map there first (MultiResolutionMap._scaled).
    m = MultiResolutionMap((2, 3), (-1.0, 0.0), (1.0, 2.0))
    m._to(torch.device("meta"))
    for name in ("lo", "hi", "_span", "_n_col", "_n_max", "_stride", "offsets"):
        assert getattr(m, name).device.type == "meta", name


def test_repr_names_the_resolutions_and_box():
    position = MultiResolutionMap((2, 3), 0.0, (1.0, 2.0))
    assert repr(position) == "MultiResolutionMap(resolutions=(2, 3), lo=[0.0, 0.0], hi=[1.0, 2.0])"
    assert repr(ConjunctiveMap(position, 3, 2.5)) == (
        f"ConjunctiveMap(position={position!r}, velocity_tiles=3, velocity_range=2.5)")


# ---------------------------------------------------------------------------------------------
# Element tiles: one tile per resolution unless a point lies on an interior grid line
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("points", [
    [[7.0, 22.0], [1.0, 29.0], [13.0, 4.0]],  # inside tiles
    [[0.0, 22.0], [30.0, 29.0], [13.0, 0.0]],  # on the box's edges (outer lines)
    [[-5.0, 22.0], [45.0, 29.0], [13.0, 30.0]],  # beyond them
])
def test_element_tiles_are_one_whole_tile_per_resolution_off_the_interior_lines(points):
    m = MultiResolutionMap((2, 3, 5), 0.0, 30.0)
    p = torch.tensor(points)
    tiles, shares = m.element_tiles(p)
    assert tiles.shape == shares.shape == (3, 3)
    assert torch.equal(tiles, m.indices(p))
    assert shares.dtype == torch.float32 and (shares == 1.0).all()


def test_element_tiles_on_an_interior_line_are_the_corner_tiles_flattened():
    m = MultiResolutionMap((2, 3, 5), 0.0, 30.0)
    points = torch.tensor([[7.0, 22.0], [15.0, 4.0], [1.0, 29.0]])  # x = 15: N = 2's middle line
    tiles, shares = m.element_tiles(points)
    corner_tiles, corner_shares = m.corner_tiles(points)
    assert tiles.shape == shares.shape == (3, 12)
    assert torch.equal(tiles, corner_tiles.reshape(3, 12))
    assert torch.equal(shares, corner_shares.reshape(3, 12))
    batched, batched_shares = m.element_tiles(points.expand(2, 3, 2))
    assert batched.shape == batched_shares.shape == (2, 3, 12)


def test_shares_are_float32_on_the_tiles_device_whatever_torchs_defaults():
    m = MultiResolutionMap((2, 3), 0.0, 30.0)
    inside = torch.tensor([[7.0, 22.0]])
    on_line = torch.tensor([[15.0, 22.0]])
    dtype = torch.get_default_dtype()
    try:
        torch.set_default_dtype(torch.float64)
        for share in (m.corner_tiles(inside)[1], m.element_tiles(inside)[1],
                      m.element_tiles(on_line)[1]):
            assert share.dtype == torch.float32
    finally:
        torch.set_default_dtype(dtype)
    try:
        torch.set_default_device("meta")
        for share in (m.corner_tiles(inside)[1], m.element_tiles(inside)[1]):
            assert share.device.type == "cpu"
    finally:
        torch.set_default_device(None)


# ---------------------------------------------------------------------------------------------
# The conjunctive map
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("tiles", [0, -2, True, 2.0])
def test_conjunctive_map_refuses_velocity_tiles_that_are_not_integers_from_1(tiles):
    refused(lambda: ConjunctiveMap(MultiResolutionMap((2,)), tiles, 1.0),
            f"velocity_tiles must be an integer >= 1, got {tiles!r}")


@pytest.mark.parametrize("velocity_range", [0, -1.0, "x"])
def test_conjunctive_map_refuses_a_velocity_range_that_is_not_positive(velocity_range):
    refused(lambda: ConjunctiveMap(MultiResolutionMap((2,)), 2, velocity_range),
            f"velocity_range must be > 0, got velocity_range={velocity_range!r}")


def test_conjunctive_map_with_one_velocity_tile_is_the_position_map():
    position = MultiResolutionMap((2, 3), 0.0, 1.0)
    m = ConjunctiveMap(position, 1, 1.0)
    points = torch.tensor([[0.9, 0.1, 5.0, -5.0], [0.2, 0.7, 0.0, 0.0]])
    assert torch.equal(m.indices(points), position.indices(points[:, :2]))


def test_conjunctive_map_velocity_tiles_cover_minus_to_plus_the_range():
    position = MultiResolutionMap((2, 3, 5), 0.0, 1.0)
    m = ConjunctiveMap(position, velocity_tiles=2, velocity_range=2.0)
    assert m.resolutions == (2, 3, 5) and m.num_resolutions == 3
    assert m.offsets.dtype == torch.long and m.offsets.tolist() == [0, 16, 52]
    # velocity (1.5, -0.5): x tile 1 of [-2, 0) | [0, 2], y tile 0: velocity tile 1
    points = torch.tensor([[0.1, 0.1, 1.5, -0.5], [0.1, 0.1, -1.5, 0.5]])
    got = m.indices(points)
    assert got.dtype == torch.long
    assert got.tolist() == [[1, 16 + 1, 52 + 1], [2, 16 + 2, 52 + 2]]
    # points of any batch shape, a single point included
    assert m.indices(points.expand(3, 2, 4)).shape == (3, 2, 3)
    assert m.indices(points[0]).tolist() == got[0].tolist()


@pytest.mark.parametrize("points, shape", [(torch.zeros(1, 2), "(1, 2)"), ([0.0] * 4, "()")])
def test_conjunctive_map_refuses_points_that_are_not_4_wide_naming_their_shape(points, shape):
    m = ConjunctiveMap(MultiResolutionMap((2,)), 2, 1.0)
    refused(lambda: m.indices(points),
            f"a conjunctive map needs points [..., 4] (x, y, v_x, v_y), got shape {shape}")
