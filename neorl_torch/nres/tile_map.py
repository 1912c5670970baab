"""NRES tile maps: 2-D points to active tiles, at one resolution or a stack of resolutions.

A map of resolution N cuts ``[lo, hi]^2`` into N x N tiles; exactly one tile is active for any
point (points outside the box land in a border tile). Per axis
``i = clip(floor((x - lo) / (hi - lo) * N), 0, N - 1)`` and the tile is ``k = i_y * N + i_x``.
A multi-resolution map concatenates the one-hot codes of several resolutions; its features are
``offset_N + k`` and exactly one feature per resolution is active. Hot paths carry these active
indices, never dense one-hots.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

#: The paper's resolutions: the primes up to 13.
PAPER_RESOLUTIONS = (2, 3, 5, 7, 11, 13)


def _check_bounds(
    lo: Sequence[float] | float, hi: Sequence[float] | float
) -> tuple[torch.Tensor, torch.Tensor]:
    lo_t = torch.as_tensor(lo, dtype=torch.float64).expand(2).clone()
    hi_t = torch.as_tensor(hi, dtype=torch.float64).expand(2).clone()
    if not (torch.isfinite(lo_t).all() and torch.isfinite(hi_t).all()) or (hi_t <= lo_t).any():
        raise ValueError(
            f"tile map bounds must be finite with hi > lo on both axes, got lo={lo!r}, hi={hi!r}"
        )
    return lo_t, hi_t


def check_points(points: torch.Tensor, name: str = "points") -> None:
    """Raise ``ValueError`` unless ``points`` is a float tensor [..., 2] without NaN."""
    if not torch.is_tensor(points) or not points.is_floating_point() or points.shape[-1:] != (2,):
        raise ValueError(
            f"{name} must be a float tensor of shape [..., 2], got "
            f"{type(points).__name__} {getattr(points, 'dtype', '')} "
            f"shape {tuple(getattr(points, 'shape', ()))}"
        )
    if torch.isnan(points).any():
        raise ValueError(f"{name} contain NaN; a tile map needs real coordinates")


class MultiResolutionMap:
    """A stack of N x N tile maps over one box ``[lo, hi]^2`` (a single map is a stack of one).

    Args:
        resolutions (sequence of int): the resolutions N, each >= 1, distinct.
        lo (float or pair): lower corner of the box (x, y).
        hi (float or pair): upper corner of the box (x, y).

    Attributes:
        num_features (int): F = sum of N^2.
        offsets (LongTensor, [M]): first feature index of each resolution.

    Examples:
        >>> m = MultiResolutionMap((2, 3), 0.0, 1.0)
        >>> m.num_features
        13
        >>> m.indices(torch.tensor([[0.9, 0.1]])).tolist()
        [[1, 6]]
    """

    def __init__(
        self,
        resolutions: Sequence[int] = PAPER_RESOLUTIONS,
        lo: Sequence[float] | float = 0.0,
        hi: Sequence[float] | float = 1.0,
    ) -> None:
        resolutions = tuple(resolutions) if not isinstance(resolutions, int) else (resolutions,)
        if (
            not resolutions
            or any(not isinstance(n, int) or isinstance(n, bool) or n < 1 for n in resolutions)
            or len(set(resolutions)) != len(resolutions)
        ):
            raise ValueError(
                f"resolutions must be distinct positive integers, got resolutions={resolutions!r}"
            )
        self.resolutions = resolutions
        self.lo, self.hi = _check_bounds(lo, hi)
        sizes = [n * n for n in resolutions]
        self.sizes = torch.tensor(sizes)
        self.offsets = torch.tensor([0, *sizes[:-1]]).cumsum(0)
        self.num_features = int(sum(sizes))
        n = torch.tensor(resolutions, dtype=torch.float64)
        self._span = self.hi - self.lo  # [2]
        self._n_col = n[:, None]  # [M, 1]
        self._n_max = self._n_col - 1  # [M, 1], highest tile index per axis
        self._stride = torch.stack([torch.ones_like(n), n], dim=-1).long()  # [M, 2]: (1, N)

    @property
    def num_resolutions(self) -> int:
        """M, the number of resolutions (active features per point)."""
        return len(self.resolutions)

    def resolution_of_feature(self) -> torch.Tensor:
        """LongTensor [F]: for each feature, the position of its resolution in ``resolutions``."""
        return torch.repeat_interleave(torch.arange(self.num_resolutions), self.sizes)

    def _scaled(self, points: torch.Tensor) -> torch.Tensor:
        """Continuous tile coordinates u = (x - lo) / (hi - lo) * N, [..., M, 2] float64."""
        check_points(points)
        if points.device != self.lo.device:
            self._to(points.device)
        unit = (points.to(torch.float64) - self.lo) / self._span  # [..., 2]
        return unit.unsqueeze(-2) * self._n_col  # [..., M, 2]

    def _to(self, device: torch.device) -> None:
        for name in ("lo", "hi", "_span", "_n_col", "_n_max", "_stride", "offsets"):
            setattr(self, name, getattr(self, name).to(device))

    def indices(self, points: torch.Tensor) -> torch.Tensor:
        """Active feature of each resolution.

        Args:
            points (Tensor, [..., 2]): points (x, y); NaN raises ``ValueError``.

        Returns:
            LongTensor, [..., M]: ``offset_N + i_y * N + i_x`` per resolution.
        """
        i = self._scaled(points).floor_().clamp_(min=0).clamp_(max=self._n_max).long()
        return (i * self._stride).sum(dim=-1).add_(self.offsets)

    def corner_tiles(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The tiles a point touches, with equal shares, for spreading a desire over tiles.

        A point inside a tile touches only that tile; a point exactly on an edge between two
        tiles touches both (1/2 each), on a corner of four tiles all four (1/4 each).

        Args:
            points (Tensor, [..., 2]): points (x, y); NaN raises ``ValueError``.

        Returns:
            tiles (LongTensor, [..., M, 4]): feature indices (repeats allowed).
            shares (Tensor, [..., M, 4] float32): each 1/4; repeats add up.
        """
        u = self._scaled(points)
        upper = u.floor().clamp_(min=0).clamp_(max=self._n_max).long()  # [..., M, 2]
        on_edge = (u == u.floor()) & (u > 0) & (u < self._n_col)  # interior grid line
        lower = torch.where(on_edge, upper - 1, upper)
        ix = torch.stack([lower[..., 0], upper[..., 0], lower[..., 0], upper[..., 0]], dim=-1)
        iy = torch.stack([lower[..., 1], lower[..., 1], upper[..., 1], upper[..., 1]], dim=-1)
        n = self._stride[:, 1:]  # [M, 1]: N of each resolution
        tiles = self.offsets[:, None] + iy * n + ix
        shares = torch.full(tiles.shape, 0.25, dtype=torch.float32, device=tiles.device)
        return tiles, shares

    def element_tiles(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Tiles and shares of points for desire, compactly.

        They are [..., M] with share 1 when no point lies on an interior grid line (the usual
        case), else :meth:`corner_tiles` flattened to [..., 4 M]. Both spread every point's desire
        exactly as docs/design.md says ("Behaviour from desire").
        """
        u = self._scaled(points)
        floor = u.floor()
        if bool(((u == floor) & (u > 0) & (u < self._n_col)).any()):
            tiles, shares = self.corner_tiles(points)
            return tiles.flatten(-2), shares.flatten(-2)
        i = floor.clamp_(min=0).clamp_(max=self._n_max).long()
        tiles = (i * self._stride).sum(dim=-1).add_(self.offsets)
        return tiles, torch.ones(tiles.shape, dtype=torch.float32, device=tiles.device)

    def tile_centres(self) -> torch.Tensor:
        """Tensor [F, 2] float64: the centre of every feature's tile."""
        centres = []
        for n in self.resolutions:
            c = (torch.arange(n, dtype=torch.float64) + 0.5) / n
            gy, gx = torch.meshgrid(c, c, indexing="ij")
            centres.append(torch.stack([gx.reshape(-1), gy.reshape(-1)], dim=-1))
        return self.lo + torch.cat(centres) * (self.hi - self.lo)

    def __repr__(self) -> str:
        return (
            f"MultiResolutionMap(resolutions={self.resolutions}, lo={self.lo.tolist()}, "
            f"hi={self.hi.tolist()})"
        )


class TileMap(MultiResolutionMap):
    """A single N x N map: a multi-resolution map of one resolution (features ``0 .. N^2 - 1``)."""

    def __init__(
        self, n: int, lo: Sequence[float] | float = 0.0, hi: Sequence[float] | float = 1.0
    ) -> None:
        super().__init__((n,), lo, hi)

    @property
    def n(self) -> int:
        """The resolution N."""
        return self.resolutions[0]


class ConjunctiveMap:
    """Position tiles crossed with coarse velocity tiles: a conjunctive code of (x, v).

    For every resolution N of ``position`` there is one block of ``N^2 * V^2`` features: the
    position tile (``N x N`` over the position map's box) times the velocity tile (``V x V`` over
    ``[-velocity_range, velocity_range]^2``). Exactly one feature per resolution is active, so the
    map stacks with a position map in an OVF layer (per-map coupling pairs block i with the
    position map's resolution i). It tells an approach at speed from one at rest, which position
    alone cannot in an inertial world.

    Args:
        position (MultiResolutionMap): the position tiles (usually the navigation map).
        velocity_tiles (int): V, velocity tiles per axis (>= 1).
        velocity_range (float): the velocity tiles cover ``[-range, range]^2``; faster points land
            in the border tiles.

    Points are ``[..., 4]``: (x, y, v_x, v_y).

    Examples:
        >>> m = ConjunctiveMap(MultiResolutionMap((2,), 0.0, 1.0), velocity_tiles=3,
        ...                    velocity_range=1.0)
        >>> m.num_features
        36
        >>> m.indices(torch.tensor([[0.9, 0.1, 0.0, -0.9]])).tolist()
        [[10]]
    """

    def __init__(
        self, position: MultiResolutionMap, velocity_tiles: int, velocity_range: float
    ) -> None:
        if not isinstance(velocity_tiles, int) or isinstance(velocity_tiles, bool) \
                or velocity_tiles < 1:
            raise ValueError(f"velocity_tiles must be an integer >= 1, got {velocity_tiles!r}")
        if not (isinstance(velocity_range, (int, float)) and velocity_range > 0):
            raise ValueError(f"velocity_range must be > 0, got velocity_range={velocity_range!r}")
        self.position = position
        self.velocity = TileMap(velocity_tiles, -float(velocity_range), float(velocity_range))
        self.velocity_tiles = velocity_tiles
        self.resolutions = position.resolutions
        v2 = velocity_tiles * velocity_tiles
        self.sizes = position.sizes * v2
        self.offsets = torch.cat([torch.zeros(1, dtype=torch.long), self.sizes[:-1]]).cumsum(0)
        self.num_features = int(self.sizes.sum())

    @property
    def num_resolutions(self) -> int:
        """M, as the position map's."""
        return self.position.num_resolutions

    def indices(self, points: torch.Tensor) -> torch.Tensor:
        """Active feature of each resolution for points ``[..., 4]`` (x, y, v_x, v_y): [..., M]."""
        if not torch.is_tensor(points) or points.shape[-1:] != (4,):
            raise ValueError(
                f"a conjunctive map needs points [..., 4] (x, y, v_x, v_y), got shape "
                f"{tuple(getattr(points, 'shape', ()))}"
            )
        local = self.position.indices(points[..., :2]) - self.position.offsets  # [..., M]
        velocity = self.velocity.indices(points[..., 2:])  # [..., 1]
        v2 = self.velocity_tiles * self.velocity_tiles
        return local * v2 + velocity + self.offsets

    def __repr__(self) -> str:
        return (
            f"ConjunctiveMap(position={self.position}, velocity_tiles={self.velocity_tiles}, "
            f"velocity_range={float(self.velocity.hi[0])})"
        )
