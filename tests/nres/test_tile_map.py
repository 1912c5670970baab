"""NRES tile maps (docs/design.md): the index formula, offsets, borders, errors, corners."""

from __future__ import annotations

import math
import re

import pytest
import torch

from neorl_torch.nres.tile_map import PAPER_RESOLUTIONS, MultiResolutionMap, TileMap


def expected_feature(point: tuple[float, float], resolutions, lo, hi) -> list[int]:
    """The spec's formula, one scalar at a time: offset_N + i_y * N + i_x per resolution."""
    out, offset = [], 0
    for n in resolutions:
        i = [
            min(max(math.floor((point[axis] - lo[axis]) / (hi[axis] - lo[axis]) * n), 0), n - 1)
            for axis in (0, 1)
        ]
        out.append(offset + i[1] * n + i[0])
        offset += n * n
    return out


def dense_shares(tiles: torch.Tensor, shares: torch.Tensor, num_features: int) -> torch.Tensor:
    """Sum the shares per feature: [..., D] pairs -> [..., F]."""
    dense = torch.zeros(*tiles.shape[:-1], num_features, dtype=torch.float64)
    return dense.scatter_add_(-1, tiles, shares.to(torch.float64))


# ---------------------------------------------------------------------------------------------
# Features and the index formula
# ---------------------------------------------------------------------------------------------


def test_paper_stack_has_377_features_with_one_block_per_resolution():
    m = MultiResolutionMap()
    assert m.resolutions == PAPER_RESOLUTIONS == (2, 3, 5, 7, 11, 13)
    assert m.num_resolutions == 6
    assert m.num_features == 4 + 9 + 25 + 49 + 121 + 169 == 377
    # Block N starts after the squares of the resolutions before it.
    assert m.offsets.tolist() == [0, 4, 13, 38, 87, 208]


def test_indices_follow_the_floor_formula_on_random_points():
    lo, hi = (-2.0, 10.0), (6.0, 12.5)  # not square, not at the origin
    resolutions = (2, 3, 5, 7, 11, 13)
    m = MultiResolutionMap(resolutions, lo, hi)
    generator = torch.Generator().manual_seed(0)
    # Points inside the box and up to a quarter of a side beyond it on every edge.
    unit = torch.rand(300, 2, generator=generator, dtype=torch.float64) * 1.5 - 0.25
    points = torch.tensor(lo) + unit * (torch.tensor(hi) - torch.tensor(lo))
    got = m.indices(points)
    assert got.shape == (300, 6) and got.dtype == torch.long
    for p, row in zip(points.tolist(), got.tolist(), strict=True):
        assert row == expected_feature(p, resolutions, lo, hi), p


def test_indices_keep_leading_batch_dims_and_accept_float32():
    m = MultiResolutionMap((2, 3), 0.0, 1.0)
    points = torch.rand(4, 5, 3, 2, generator=torch.Generator().manual_seed(1))
    got = m.indices(points)
    assert got.shape == (4, 5, 3, 2)
    torch.testing.assert_close(got.reshape(-1, 2), m.indices(points.reshape(-1, 2).double()))


def test_tile_index_is_row_major_y_times_n_plus_x():
    m = TileMap(3, 0.0, 3.0)
    points = torch.tensor([[2.5, 0.5], [0.5, 2.5], [1.5, 0.5], [0.5, 1.5], [2.5, 2.5]])
    # (i_x, i_y) = (2, 0), (0, 2), (1, 0), (0, 1), (2, 2).
    assert m.indices(points).squeeze(-1).tolist() == [2, 6, 1, 3, 8]


def test_exactly_one_feature_is_active_per_resolution():
    m = MultiResolutionMap()
    points = torch.rand(200, 2, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    phi = m.indices(points)  # [200, 6]
    one_hot = torch.zeros(200, m.num_features).scatter_(1, phi, 1.0)
    assert (one_hot.sum(dim=1) == 6).all()
    for i, n in enumerate(m.resolutions):
        block = one_hot[:, int(m.offsets[i]) : int(m.offsets[i]) + n * n]
        assert (block.sum(dim=1) == 1).all(), n


def test_point_on_an_interior_grid_line_belongs_to_the_upper_tile():
    m = TileMap(4, 0.0, 4.0)
    assert m.indices(torch.tensor([[1.0, 0.5], [0.5, 3.0]])).squeeze(-1).tolist() == [1, 12]


def test_point_on_the_upper_bound_lands_in_the_last_tile():
    m = TileMap(5, 0.0, 1.0)
    assert m.indices(torch.tensor([[1.0, 1.0], [0.0, 0.0]])).squeeze(-1).tolist() == [24, 0]


@pytest.mark.parametrize(
    ("point", "i_x", "i_y"),
    [
        ((-0.5, 0.3), 0, 1),
        ((7.0, 0.3), 4, 1),
        ((0.3, -3.0), 1, 0),
        ((0.3, 1e6), 1, 4),
        ((-1e300, 1e300), 0, 4),
        ((math.inf, -math.inf), 4, 0),
    ],
)
def test_point_outside_bounds_lands_in_border_tile(point, i_x, i_y):
    m = TileMap(5, 0.0, 1.0)
    assert m.indices(torch.tensor([point], dtype=torch.float64)).item() == i_y * 5 + i_x


def test_tile_centres_lie_in_their_own_tiles():
    m = MultiResolutionMap((2, 3, 5), (-1.0, 0.0), (1.0, 4.0))
    centres = m.tile_centres()  # [F, 2]
    phi = m.indices(centres)  # [F, M]
    resolution = torch.repeat_interleave(torch.arange(3), torch.tensor([4, 9, 25]))
    assert phi[torch.arange(m.num_features), resolution].tolist() == list(range(m.num_features))


def test_tile_map_is_a_stack_of_one_resolution():
    m = TileMap(7, -1.0, 1.0)
    assert m.n == 7 and m.resolutions == (7,) and m.num_features == 49
    assert m.offsets.tolist() == [0]


# ---------------------------------------------------------------------------------------------
# Errors
# ---------------------------------------------------------------------------------------------


def test_nan_position_raises():
    m = MultiResolutionMap((2, 3), 0.0, 1.0)
    with pytest.raises(ValueError, match=re.escape("points contain NaN")):
        m.indices(torch.tensor([[0.5, 0.5], [math.nan, 0.2]]))
    with pytest.raises(ValueError, match=re.escape("points contain NaN")):
        m.corner_tiles(torch.tensor([[0.5, math.nan]]))


@pytest.mark.parametrize(
    "points",
    [torch.tensor([[1, 0]]), torch.zeros(4, 3), [[0.5, 0.5]]],
    ids=["integer", "three-coordinates", "list"],
)
def test_points_that_are_not_float_pairs_raise(points):
    m = MultiResolutionMap((2, 3), 0.0, 1.0)
    message = "points must be a float tensor of shape [..., 2]"
    with pytest.raises(ValueError, match=re.escape(message)):
        m.indices(points)


@pytest.mark.parametrize("resolutions", [(), (0, 3), (2, 2), (2.0, 3), (True,), (-5,)])
def test_bad_resolutions_raise_naming_the_parameter(resolutions):
    message = f"resolutions must be distinct positive integers, got resolutions={resolutions!r}"
    with pytest.raises(ValueError, match=re.escape(message)):
        MultiResolutionMap(resolutions, 0.0, 1.0)


def test_bad_tile_map_resolution_raises():
    with pytest.raises(ValueError, match=re.escape("got resolutions=(0,)")):
        TileMap(0)


@pytest.mark.parametrize(
    ("lo", "hi"),
    [(1.0, 1.0), (2.0, 1.0), ((0.0, 1.0), (1.0, 0.5)), (0.0, math.inf), (math.nan, 1.0)],
)
def test_bad_bounds_raise_naming_lo_and_hi(lo, hi):
    message = f"tile map bounds must be finite with hi > lo on both axes, got lo={lo!r}, hi={hi!r}"
    with pytest.raises(ValueError, match=re.escape(message)):
        MultiResolutionMap((2, 3), lo, hi)


# ---------------------------------------------------------------------------------------------
# Corner tiles: spreading an element's desire
# ---------------------------------------------------------------------------------------------


def test_interior_point_touches_only_its_own_tile_four_times_a_quarter():
    m = MultiResolutionMap((2, 3, 5), 0.0, 30.0)
    point = torch.tensor([[7.0, 22.0]])
    tiles, shares = m.corner_tiles(point)
    assert tiles.shape == shares.shape == (1, 3, 4)
    assert shares.dtype == torch.float32
    torch.testing.assert_close(shares, torch.full((1, 3, 4), 0.25))
    assert (tiles == m.indices(point).unsqueeze(-1)).all()


def test_point_on_an_edge_touches_the_two_tiles_beside_it():
    m = TileMap(3, 0.0, 3.0)
    # x = 1 is the line between columns 0 and 1; y = 2.5 is inside row 2.
    tiles, shares = m.corner_tiles(torch.tensor([[1.0, 2.5]]))
    dense = dense_shares(tiles[0, 0], shares[0, 0], 9)
    expected = torch.zeros(9, dtype=torch.float64)
    expected[[6, 7]] = 0.5
    torch.testing.assert_close(dense, expected)
    # The same on a horizontal line.
    tiles, shares = m.corner_tiles(torch.tensor([[0.5, 2.0]]))
    expected = torch.zeros(9, dtype=torch.float64)
    expected[[3, 6]] = 0.5
    torch.testing.assert_close(dense_shares(tiles[0, 0], shares[0, 0], 9), expected)


def test_point_on_a_corner_touches_the_four_tiles_around_it():
    m = TileMap(3, 0.0, 3.0)
    tiles, shares = m.corner_tiles(torch.tensor([[2.0, 1.0]]))
    dense = dense_shares(tiles[0, 0], shares[0, 0], 9)
    expected = torch.zeros(9, dtype=torch.float64)
    expected[[1, 2, 4, 5]] = 0.25  # columns 1, 2 of rows 0, 1
    torch.testing.assert_close(dense, expected)


@pytest.mark.parametrize("point", [(0.0, 1.5), (3.0, 1.5), (0.0, 0.0), (3.0, 3.0), (-1.0, 2.0)])
def test_point_on_or_beyond_the_outer_bound_touches_only_its_border_tile(point):
    m = TileMap(3, 0.0, 3.0)
    p = torch.tensor([point])
    tiles, shares = m.corner_tiles(p)
    if point == (-1.0, 2.0):
        # Beyond the left bound, on the line y = 2: the two border tiles beside that line.
        assert sorted(set(tiles.flatten().tolist())) == [3, 6]
    else:
        assert (tiles == m.indices(p).unsqueeze(-1)).all()
    assert float(shares.sum()) == 1.0


def test_ovc_origin_is_the_centre_tile_at_odd_n_and_the_2x2_tiles_at_even_n():
    world = 250.0
    m = MultiResolutionMap((*PAPER_RESOLUTIONS, 4, 6), -world, world)
    tiles, shares = m.corner_tiles(torch.zeros(1, 2, dtype=torch.float64))
    dense = dense_shares(tiles.reshape(1, -1), shares.reshape(1, -1), m.num_features)[0]
    for i, n in enumerate(m.resolutions):
        block = dense[int(m.offsets[i]) : int(m.offsets[i]) + n * n].view(n, n)  # [i_y, i_x]
        expected = torch.zeros(n, n, dtype=torch.float64)
        if n % 2:
            expected[n // 2, n // 2] = 1.0
        else:
            expected[n // 2 - 1 : n // 2 + 1, n // 2 - 1 : n // 2 + 1] = 0.25
        torch.testing.assert_close(block, expected, msg=f"N={n}")


def test_element_tiles_spread_desire_exactly_as_corner_tiles():
    m = MultiResolutionMap((2, 3, 5), 0.0, 30.0)
    interior = torch.tensor([[[7.0, 22.0], [1.0, 29.0]], [[13.0, 4.0], [25.0, 25.0]]])
    on_lines = torch.tensor([[[15.0, 22.0], [10.0, 20.0]], [[13.0, 4.0], [6.0, 9.0]]])
    for points in (interior, on_lines):
        want = dense_shares(*[t.flatten(-2) for t in m.corner_tiles(points)], m.num_features)
        got = dense_shares(*m.element_tiles(points), m.num_features)
        torch.testing.assert_close(got, want)


def test_conjunctive_map_crosses_each_resolution_with_the_velocity_tiles():
    from neorl_torch.nres.tile_map import ConjunctiveMap

    position = MultiResolutionMap((2, 3), 0.0, 1.0)
    m = ConjunctiveMap(position, velocity_tiles=2, velocity_range=1.0)
    assert m.num_resolutions == 2
    assert m.sizes.tolist() == [16, 36] and m.offsets.tolist() == [0, 16]
    assert m.num_features == 52
    points = torch.tensor([[0.9, 0.1, -0.5, 0.5], [0.9, 0.1, 0.5, 0.5]])
    # (0.9, 0.1): N2 tile 1, N3 tile 2; velocity (-0.5, 0.5) tile (0, 1) = 2, (0.5, 0.5) = 3.
    assert m.indices(points).tolist() == [[1 * 4 + 2, 16 + 2 * 4 + 2], [1 * 4 + 3, 16 + 2 * 4 + 3]]
    with pytest.raises(ValueError, match=r"points \[\.\.\., 4\]"):
        m.indices(torch.zeros(1, 2))
