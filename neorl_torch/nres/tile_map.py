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
        exactly as DESIGN section 6 says.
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
