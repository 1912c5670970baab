"""NRES over any Box observation: two chosen dimensions as one 2-D space, desire on a region.

The paper's claim is that neoRL navigates any space a pair of numbers can describe ("conceptual
space"), not only a room. :class:`BoxModality` makes that concrete for any Gymnasium env with a
``Box`` observation: two chosen dimensions of the observation vector are the navigation point,
tiled by the same multi-resolution maps as the place cells (bounds from the observation space or
given), and the desire is a **region** of those two dimensions (for Mountain Car: the position at
the flag, any velocity). Further chosen dimensions can be crossed with the tiles as coarse
"velocity" tiles (:class:`~neorl_torch.nres.tile_map.ConjunctiveMap`), so that the OVFs tell a
point at one speed from the same point at another.

A region's desire over the tiles is geometric: each tile weighs the fraction of its area that lies
inside the region (1 for a tile wholly inside, 0 for one outside), at every resolution. The agent
needs no visit of the region and no reward to know where to go; the OVFs, which learn from every
transition whatever the agent wants, supply how. A new region (:meth:`BoxModality.set_region`)
changes behaviour on the next step with nothing relearned.

States are TensorDicts with the observation under ``observation_key`` ``[B*, d]``; the modality
has one stream.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import torch
from tensordict import TensorDictBase

from neorl_torch.nres.modalities import Modality, _SelfMotion
from neorl_torch.nres.tile_map import PAPER_RESOLUTIONS, MultiResolutionMap

#: Key of the observation vector the modality reads (as Gymnasium and torchrl name it).
OBSERVATION_KEY = "observation"
#: Key of a transition's learn mask [B*] in the next state (optional; absent: learn every one).
LEARN_MASK = "learn_mask"


def dimension_names(width: int, names: Sequence[str] | None = None) -> tuple[str, ...]:
    """Names of the observation's dimensions: ``names`` if given, else ``dim0 .. dim{d-1}``."""
    if names is None:
        return tuple(f"dim{i}" for i in range(width))
    names = tuple(names)
    if len(names) != width or len(set(names)) != width or not all(
        isinstance(n, str) and n for n in names
    ):
        raise ValueError(
            f"names must be {width} distinct non-empty strings, one per observation dimension, "
            f"got names={list(names)!r}"
        )
    return names


def resolve_dimension(dim: int | str, names: Sequence[str]) -> int:
    """The index of a dimension given by index or name (``"position"``, ``"dim3"``)."""
    if isinstance(dim, bool) or not isinstance(dim, (int, str)):
        raise ValueError(f"a dimension is an index or a name, got {dim!r}")
    if isinstance(dim, int):
        if not 0 <= dim < len(names):
            raise ValueError(
                f"dimension {dim} is out of range for an observation of {len(names)} dimensions "
                f"(allowed 0 .. {len(names) - 1})"
            )
        return dim
    if dim in names:
        return list(names).index(dim)
    if dim.startswith("dim") and dim[3:].isdigit() and int(dim[3:]) < len(names):
        return int(dim[3:])
    raise ValueError(f"unknown dimension {dim!r}; the observation's dimensions are {list(names)}")


def bounds_of(
    space_low: Sequence[float], space_high: Sequence[float], dims: Sequence[int],
    given: Mapping[int, Sequence[float]] | None = None, names: Sequence[str] | None = None,
) -> tuple[list[float], list[float]]:
    """Tile bounds ``(lo, hi)`` of ``dims``: the given ones, else the observation space's.

    Raises:
        ValueError: a dimension without finite bounds in the space and none given, or
            ``lo >= hi``.
    """
    names = dimension_names(len(space_low), names)
    lo, hi = [], []
    for d in dims:
        pair = (given or {}).get(d, (space_low[d], space_high[d]))
        try:
            a, b = (float(v) for v in pair)
        except (TypeError, ValueError):
            raise ValueError(
                f"bounds of {names[d]!r} must be two numbers [lo, hi], got {pair!r}"
            ) from None
        if not (math.isfinite(a) and math.isfinite(b)):
            raise ValueError(
                f"dimension {names[d]!r} has bounds [{a:g}, {b:g}] in the observation space; "
                f"a tile map needs finite bounds: give them (bounds: {{{names[d]}: [lo, hi]}})"
            )
        if not a < b:
            raise ValueError(f"bounds of {names[d]!r} need lo < hi, got [{a:g}, {b:g}]")
        lo.append(a)
        hi.append(b)
    return lo, hi


def region_weights(tile_map: MultiResolutionMap, lo: Sequence[float], hi: Sequence[float]
                   ) -> torch.Tensor:
    """Fraction of each tile's area inside the box ``[lo, hi]`` (per axis), float32 [F].

    Per axis the overlap of a tile ``[a, b]`` with ``[lo, hi]`` is
    ``max(0, min(b, hi) - max(a, lo)) / (b - a)``; a tile's weight is the product over the two
    axes. A region reaching beyond the map counts the border tiles as far as the map goes.
    """
    weights = []
    span = (tile_map.hi - tile_map.lo).tolist()
    for n in tile_map.resolutions:
        per_axis = []
        for axis in range(2):
            edges = tile_map.lo[axis].item() + torch.arange(n + 1, dtype=torch.float64) \
                * span[axis] / n
            a, b = edges[:-1], edges[1:]
            inside = (torch.minimum(b, torch.tensor(hi[axis], dtype=torch.float64))
                      - torch.maximum(a, torch.tensor(lo[axis], dtype=torch.float64)))
            fraction = inside.clamp_min(0) / (b - a)
            # A region edge on a tile edge computes a sliver of float rounding, not overlap.
            per_axis.append(torch.where(fraction < 1e-9, 0.0, fraction))
        fx, fy = per_axis
        weights.append((fy[:, None] * fx[None, :]).reshape(-1))  # tile k = i_y * N + i_x
    return torch.cat(weights).to(torch.float32)


def in_region(observations: torch.Tensor, names: Sequence[str],
              region: Mapping[int | str, Sequence[float]] | None) -> torch.Tensor:
    """Whether observations ``[..., d]`` lie in a region ``{dimension: [lo, hi]}``.

    Bounds are included; returns BoolTensor [...]; an empty or None region contains nothing.
    """
    inside = torch.ones(observations.shape[:-1], dtype=torch.bool)
    if not region:
        return ~inside
    for key, (a, b) in region.items():
        x = observations[..., resolve_dimension(key, names)]
        inside &= (x >= a) & (x <= b)
    return inside


class BoxModality(_SelfMotion, Modality):
    """Two dimensions of a Box observation as an NRES modality, desire on a region of them.

    Args:
        observation_width (int): d, the length of the observation vector.
        dims (pair of int or str): the observation dimensions that make the 2-D space, by
            index or name.
        bounds (pair of pairs): ``((lo_x, lo_y), (hi_x, hi_y))`` of the tiles (see
            :func:`bounds_of` to take them from an observation space).
        region (mapping, optional): the desired region, ``{dimension: [lo, hi]}`` for one or both
            of ``dims`` (a dimension left out is unrestricted); None desires nothing.
        names (sequence of str, optional): names of the observation's d dimensions.
        resolutions (sequence of int): tile map resolutions.
        observation_key (str): TensorDict key of the observation ``[B*, d]``.
        velocity_dims (pair of int or str, optional): two further dimensions crossed with the
            tiles as V x V coarse tiles (``velocity_tiles``) or added as their own map
            (``velocity_resolutions``); their values are scaled by ``velocity_bounds`` to
            ``[-1, 1]``.
        velocity_bounds (pair of pairs, optional): ``((lo_u, lo_v), (hi_u, hi_v))`` of the
            velocity dims; required with them.
        velocity_tiles, velocity_resolutions: as for
            :class:`~neorl_torch.nres.modalities.PlaceCells`.
        name (str): the modality's name.
    """

    desire_source = "elements"

    def __init__(
        self,
        observation_width: int,
        dims: Sequence[int | str],
        bounds: Sequence[Sequence[float]],
        region: Mapping[int | str, Sequence[float]] | None = None,
        names: Sequence[str] | None = None,
        resolutions: Sequence[int] = PAPER_RESOLUTIONS,
        observation_key: str = OBSERVATION_KEY,
        velocity_dims: Sequence[int | str] | None = None,
        velocity_bounds: Sequence[Sequence[float]] | None = None,
        velocity_tiles: int | None = None,
        velocity_resolutions: Sequence[int] | None = None,
        name: str = "box",
    ) -> None:
        if isinstance(observation_width, bool) or not isinstance(observation_width, int) \
                or observation_width < 1:
            raise ValueError(f"observation_width must be an integer >= 1, got "
                             f"{observation_width!r}")
        self.names = dimension_names(observation_width, names)
        self.dims = self._pair("dims", dims)
        self.navigation_map = MultiResolutionMap(resolutions, bounds[0], bounds[1])
        self.observation_key = observation_key
        self.name = name
        self.velocity_dims: tuple[int, int] | None = None
        if velocity_dims is not None:
            self.velocity_dims = self._pair("velocity_dims", velocity_dims)
            if set(self.velocity_dims) & set(self.dims):
                raise ValueError(
                    f"velocity_dims {list(velocity_dims)} must differ from dims {list(dims)}"
                )
            if velocity_bounds is None:
                raise ValueError("velocity_dims need velocity_bounds ((lo_u, lo_v), (hi_u, hi_v))")
            v_lo = torch.tensor(velocity_bounds[0], dtype=torch.float32)
            v_hi = torch.tensor(velocity_bounds[1], dtype=torch.float32)
            if v_lo.shape != (2,) or v_hi.shape != (2,) or not (v_hi > v_lo).all():
                raise ValueError(f"velocity_bounds need two lo < hi pairs, got {velocity_bounds!r}")
            self._v_centre, self._v_half = (v_hi + v_lo) / 2, (v_hi - v_lo) / 2
        elif velocity_tiles is not None or velocity_resolutions is not None:
            raise ValueError("velocity_tiles / velocity_resolutions need velocity_dims")
        # The velocity dims are scaled to [-1, 1], so the velocity maps cover [-1, 1]^2.
        self._init_velocity(velocity_resolutions, 1.0, velocity_tiles)
        self.set_region(region)

    def _pair(self, what: str, dims: Sequence[int | str]) -> tuple[int, int]:
        dims = tuple(dims)
        if len(dims) != 2:
            raise ValueError(f"{what} must name two dimensions, got {what}={list(dims)!r}")
        pair = tuple(resolve_dimension(d, self.names) for d in dims)
        if pair[0] == pair[1]:
            raise ValueError(f"{what} must name two different dimensions, got {list(dims)!r}")
        return pair  # type: ignore[return-value]

    # ------------------------------------------------------------------ desire
    def set_region(self, region: Mapping[int | str, Sequence[float]] | None) -> None:
        """Desire a new region at once (None: nothing); the OVFs are untouched.

        Args:
            region: ``{dimension: [lo, hi]}`` over one or both of the modality's dims.

        Raises:
            ValueError: a dimension the map does not tile, bounds that are not ``lo < hi``
                numbers, or a region that misses the map entirely.
        """
        self.region = None if region is None else dict(region)
        if region is None:
            self._tiles = torch.zeros(0, dtype=torch.long)
            self._weights = torch.zeros(0, dtype=torch.float32)
            return
        if not isinstance(region, Mapping) or not region:
            raise ValueError(
                f"region must map one or both of the dimensions {self.dim_names} to [lo, hi], "
                f"got region={region!r}"
            )
        lo = self.navigation_map.lo.tolist()
        hi = self.navigation_map.hi.tolist()
        for key, pair in region.items():
            d = resolve_dimension(key, self.names)
            if d not in self.dims:
                raise ValueError(
                    f"region names dimension {key!r}, which this map does not tile; it tiles "
                    f"{self.dim_names}"
                )
            try:
                a, b = (float(v) for v in pair)
            except (TypeError, ValueError):
                raise ValueError(f"region[{key!r}] must be [lo, hi], got {pair!r}") from None
            if not (a < b) or math.isnan(a) or math.isnan(b):
                raise ValueError(f"region[{key!r}] needs lo < hi, got [{a:g}, {b:g}]")
            axis = self.dims.index(d)
            lo[axis], hi[axis] = max(lo[axis], a), min(hi[axis], b)
        weights = region_weights(self.navigation_map, lo, hi)
        if not bool((weights > 0).any()):
            raise ValueError(
                f"region {dict(region)!r} lies outside the map "
                f"{self.navigation_map.lo.tolist()} .. {self.navigation_map.hi.tolist()}"
            )
        self._tiles = weights.nonzero().squeeze(-1)
        self._weights = weights[self._tiles]

    @property
    def dim_names(self) -> list[str]:
        """Names of the two tiled dimensions."""
        return [self.names[d] for d in self.dims]

    def in_region(self, observations: torch.Tensor) -> torch.Tensor:
        """Whether observations ``[..., d]`` lie in the region (BoolTensor [...])."""
        return in_region(observations, self.names, self.region)

    def desire(
        self, state: TensorDictBase, desire_by_kind: torch.Tensor,
        aversion_radius: float | None = None, aversion_balance: bool = False,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The region's tiles, each weighted by its area inside times ``desire_by_kind[:, 0]``."""
        if aversion_radius is not None or aversion_balance:
            raise ValueError(
                f"{self.name}: the aversion options need elements; a region has none (got "
                f"aversion_radius={aversion_radius!r}, aversion_balance={aversion_balance!r})"
            )
        R = desire_by_kind.shape[0]
        tiles = self._tiles.expand(R, 1, -1)
        return tiles, self._weights * desire_by_kind[:, :1, None].to(torch.float32)

    # ------------------------------------------------------------------ streams
    @property
    def num_streams(self) -> int:
        """One stream: the observation's point."""
        return 1

    @property
    def in_keys(self) -> tuple[str, ...]:
        """The observation only."""
        return (self.observation_key,)

    def _observation(self, state: TensorDictBase) -> torch.Tensor:
        obs = state.get(self.observation_key)
        if obs.shape[-1] != len(self.names):
            raise ValueError(
                f"{self.name}: observations have {obs.shape[-1]} dimensions, the modality was "
                f"built for {len(self.names)}"
            )
        return obs

    def navigation_points(self, state: TensorDictBase) -> torch.Tensor:
        """The two chosen dimensions, [B*, 1, 2]."""
        return self._observation(state)[..., list(self.dims)].unsqueeze(-2)

    def next_navigation_points(
        self, state: TensorDictBase, next_state: TensorDictBase
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Where the step arrived, and whether to learn it (``next_state[LEARN_MASK]`` if given).

        A jump to a new episode's start is never handed over: the loop learns the transition
        into the episode's last state and starts the next episode afresh.
        """
        points = self.navigation_points(next_state)
        if LEARN_MASK in next_state.keys():
            return points, next_state.get(LEARN_MASK).unsqueeze(-1).to(torch.bool)
        return points, torch.ones(points.shape[:-1], dtype=torch.bool)

    def extra_points(self, state: TensorDictBase) -> list[torch.Tensor]:
        """The velocity dims scaled to ``[-1, 1]``, for every velocity map."""
        if not self.extra_maps:
            return []
        v = self._observation(state)[..., list(self.velocity_dims)].to(torch.float32)
        return self._velocity_points((v - self._v_centre) / self._v_half)

    def next_extra_points(self, next_state: TensorDictBase) -> list[torch.Tensor]:
        """As :meth:`extra_points`, where the step arrived."""
        return self.extra_points(next_state)

    def __repr__(self) -> str:
        return (f"BoxModality(dims={self.dim_names}, {self.navigation_map}, "
                f"region={self.region!r})")
