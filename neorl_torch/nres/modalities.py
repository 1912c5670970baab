"""Modalities: how a world state becomes NRES streams (docs/design.md, "Modalities and streams").

A modality turns a batch of world states into *streams*. A stream has a navigation point ``x``
(which moves when the agent acts) and elements, points with an anticipated reward that make up the
stream's desire over tiles. Every stream of a modality shares that modality's OVFs.

The learner only ever sees what :class:`Modality` exposes: active feature indices of x and x', a
validity mask for transitions, and (tile, desire) pairs. A new modality (a latent space from an
encoder, say) subclasses :class:`Modality`; the OVF layer and the agent stay untouched.

Shapes: states are TensorDicts with any leading batch shape ``B*`` (``[R]`` when acting, ``[R, T]``
when learning from a collector batch); S is the number of streams.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase

from neorl_torch import keys
from neorl_torch.nres.tile_map import PAPER_RESOLUTIONS, ConjunctiveMap, MultiResolutionMap


class Modality(ABC):
    """Base class of modalities: world state -> streams, features and desires.

    Subclasses set ``name``, ``navigation_map`` (whose tiles are the OVF targets) and optionally
    ``extra_maps`` with :meth:`extra_points`, and implement the abstract methods.
    """

    name: str
    navigation_map: MultiResolutionMap
    extra_maps: tuple[MultiResolutionMap, ...] = ()
    #: Where the stream's desire comes from: ``"elements"`` (points with an anticipated reward,
    #: :meth:`desire`) or ``"anticipated"`` (a per-tile estimate of the reward received on
    #: entering the tile, which the agent learns: :class:`~neorl_torch.agent.policy.NeoRLAgent`).
    desire_source: str = "elements"

    @property
    @abstractmethod
    def num_streams(self) -> int:
        """S, the number of streams per world state."""

    @property
    @abstractmethod
    def in_keys(self) -> tuple[str, ...]:
        """TensorDict keys of the world state this modality reads."""

    @abstractmethod
    def navigation_points(self, state: TensorDictBase) -> torch.Tensor:
        """Navigation point of each stream, [B*, S, 2]."""

    @abstractmethod
    def next_navigation_points(
        self, state: TensorDictBase, next_state: TensorDictBase
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """X' of each stream's transition and whether it may be learned.

        Returns:
            points (Tensor, [B*, S, 2]) and valid (BoolTensor, [B*, S]).
        """

    @abstractmethod
    def desire(
        self, state: TensorDictBase, desire_by_kind: torch.Tensor,
        aversion_radius: float | None = None, aversion_balance: bool = False,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Desire over the navigation map's tiles for each stream.

        Args:
            state: world states [R].
            desire_by_kind (Tensor, [R, kinds]): desire for each kind of element, per run.
            aversion_radius (float, optional): elements with negative desire count only while
                the agent is within this distance of them (a modality that cannot tell the
                distance raises ValueError when it is given).
            aversion_balance (bool): scale the negative desires of a state's elements down so
                that together they weigh no more than its positive ones.

        Returns:
            tiles (LongTensor, [R, S, D]) and desire (Tensor, [R, S, D]); repeats add up.
        """

    def extra_points(self, state: TensorDictBase) -> list[torch.Tensor]:
        """Points [B*, S, 2] for each extra map (none by default).

        A :class:`~neorl_torch.nres.tile_map.ConjunctiveMap` gets the stream's velocity here;
        its navigation point is prepended by :meth:`features`.
        """
        return []

    def next_extra_points(self, next_state: TensorDictBase) -> list[torch.Tensor]:
        """The extra maps' points where a step arrived (default: :meth:`extra_points`)."""
        return self.extra_points(next_state)

    @staticmethod
    def arrival(next_state: TensorDictBase, key: str) -> tuple[torch.Tensor, torch.Tensor]:
        """The value of ``key`` where the step ended, and whether the transition may be learned.

        If the task restarted the agent and reported the pre-restart value under
        ``("pre_reset", key)``, that value is where the transition arrived and it is valid;
        otherwise the next state's value is used and a board reset makes it invalid.

        Returns:
            value (Tensor, [B*, ...]) and valid (BoolTensor, [B*]).
        """
        reset = next_state.get(keys.BOARD_RESET)
        if (keys.PRE_RESET, key) in next_state.keys(include_nested=True):
            arrived = next_state.get((keys.PRE_RESET, key))
            return arrived, torch.ones_like(reset)
        return next_state.get(key), ~reset

    # ------------------------------------------------------------------ features
    def features(self, state: TensorDictBase) -> torch.Tensor:
        """Active features of each stream's point, LongTensor [B*, S, n]."""
        return self._features(self.navigation_points(state), self.extra_points(state))

    def next_features(
        self, state: TensorDictBase, next_state: TensorDictBase
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Active features at x' and the validity of each transition, [B*, S, n] and [B*, S]."""
        points, valid = self.next_navigation_points(state, next_state)
        return self._features(points, self.next_extra_points(next_state)), valid

    def _features(self, points: torch.Tensor, extra: list[torch.Tensor]) -> torch.Tensor:
        phi = [self.navigation_map.indices(points)]
        offset = self.navigation_map.num_features
        for m, p in zip(self.extra_maps, extra, strict=True):
            if isinstance(m, ConjunctiveMap):
                p = torch.cat([points.to(p.dtype), p], dim=-1)  # (x, v) of each stream
            phi.append(m.indices(p) + offset)
            offset += m.num_features
        return phi[0] if len(phi) == 1 else torch.cat(phi, dim=-1)

    def __repr__(self) -> str:
        extra = f", extra_maps={list(self.extra_maps)}" if self.extra_maps else ""
        return f"{type(self).__name__}({self.navigation_map}{extra})"


class _SelfMotion:
    """Mixin: optional maps of the agent's own velocity (speed cells).

    ``velocity_resolutions`` adds a velocity map (its features add to the position's);
    ``velocity_tiles`` adds a conjunctive map, position tiles crossed with V x V velocity tiles
    (:class:`~neorl_torch.nres.tile_map.ConjunctiveMap`), so that an OVF can value an action
    differently at rest and at speed. Both read the velocity where a step arrived (before a
    task's restart, when the task reports it under ``("pre_reset", "agent_velocity")``).
    """

    def _init_velocity(
        self, velocity_resolutions: Sequence[int] | None, velocity_range: float,
        velocity_tiles: int | None = None,
    ) -> None:
        maps: list = []
        if velocity_resolutions is not None or velocity_tiles is not None:
            if not velocity_range > 0:
                raise ValueError(f"velocity_range must be > 0 (px/s), got {velocity_range!r}")
        if velocity_resolutions is not None:
            maps.append(MultiResolutionMap(velocity_resolutions, -velocity_range, velocity_range))
        if velocity_tiles is not None:
            maps.append(ConjunctiveMap(self.navigation_map, velocity_tiles, velocity_range))
        self.extra_maps = tuple(maps)

    def _velocity_points(self, velocity: torch.Tensor) -> list[torch.Tensor]:
        if not self.extra_maps:
            return []
        velocity = velocity.unsqueeze(-2)  # [B*, 1, 2]
        return [velocity.expand(*velocity.shape[:-2], self.num_streams, 2)] * len(self.extra_maps)

    def extra_points(self, state: TensorDictBase) -> list[torch.Tensor]:
        """The agent's velocity for every stream and velocity map."""
        if not self.extra_maps:
            return []
        return self._velocity_points(state.get(keys.AGENT_VELOCITY))

    def next_extra_points(self, next_state: TensorDictBase) -> list[torch.Tensor]:
        """The velocity where the step arrived (before a restart, if the task reports it)."""
        if not self.extra_maps:
            return []
        velocity, _ = self.arrival(next_state, keys.AGENT_VELOCITY)
        return self._velocity_points(velocity)


class PlaceCells(_SelfMotion, Modality):
    """Place cells (PC): one stream, x = agent position in ``[0, W]^2``; elements = creeps.

    Args:
        world_size (float): W (px).
        resolutions (sequence of int): tile map resolutions.
        velocity_resolutions (sequence of int, optional): add a map of the agent's velocity
            (speed cells) with these resolutions.
        velocity_range (float): the velocity map covers ``[-range, range]^2`` (px/s).
        desire_source (str): ``"elements"`` (the creeps) or ``"anticipated"`` (learned per tile).
        velocity_tiles (int, optional): add a conjunctive map of position tiles crossed with
            V x V velocity tiles over ``[-velocity_range, velocity_range]^2``.
    """

    name = "pc"

    def __init__(
        self,
        world_size: float = 250.0,
        resolutions: Sequence[int] = PAPER_RESOLUTIONS,
        velocity_resolutions: Sequence[int] | None = None,
        velocity_range: float = 1000.0,
        desire_source: str = "elements",
        velocity_tiles: int | None = None,
    ) -> None:
        self.navigation_map = MultiResolutionMap(resolutions, 0.0, world_size)
        self._init_velocity(velocity_resolutions, velocity_range, velocity_tiles)
        self.desire_source = _check_desire_source(desire_source)

    @property
    def num_streams(self) -> int:
        """One stream: the agent's own position."""
        return 1

    @property
    def in_keys(self) -> tuple[str, ...]:
        """Agent position and velocity, board resets; the creeps when they make the desire."""
        own = (keys.AGENT_POSITION, keys.AGENT_VELOCITY, keys.BOARD_RESET)
        return own + ((keys.CREEP_POSITION, keys.CREEP_KIND) if self.desire_source == "elements"
                      else ())

    def navigation_points(self, state: TensorDictBase) -> torch.Tensor:
        """The agent's position, [B*, 1, 2]; one outside the map raises ``ValueError``."""
        position = state.get(keys.AGENT_POSITION)
        size = self.navigation_map.hi
        if bool(((position < 0) | (position > size)).any()):
            # The tiles would clamp it silently: a map sized for another world.
            raise ValueError(
                f"pc: agent positions reach {float(position.max()):g} px (and "
                f"{float(position.min()):g}), outside the place cells' map "
                f"[0, {float(size.max()):g}]^2 (px); build PlaceCells with the env's world_size"
            )
        return position.unsqueeze(-2)

    def next_navigation_points(
        self, state: TensorDictBase, next_state: TensorDictBase
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Where the agent arrived; a board reset (a jump to the centre) is not learned."""
        arrived, valid = self.arrival(next_state, keys.AGENT_POSITION)
        return arrived.unsqueeze(-2), valid.unsqueeze(-1)

    def desire(
        self, state: TensorDictBase, desire_by_kind: torch.Tensor,
        aversion_radius: float | None = None, aversion_balance: bool = False,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Each creep's desire (by its kind) on the tiles it lies in, at every resolution."""
        creeps = state.get(keys.CREEP_POSITION)  # [R, C, 2]
        value = torch.gather(desire_by_kind, 1, state.get(keys.CREEP_KIND))  # [R, C]
        value = _shape_aversion(value, state, aversion_radius, aversion_balance)
        tiles, shares = self.navigation_map.element_tiles(creeps)  # [R, C, D']
        R = creeps.shape[0]
        weights = shares * value.unsqueeze(-1).to(shares.dtype)
        return tiles.reshape(R, 1, -1), weights.reshape(R, 1, -1)


class ObjectVectorCells(_SelfMotion, Modality):
    """Object vector cells (OVC): one stream per creep, x = agent - creep in ``[-W, W]^2``.

    The element of a stream is its creep, at the origin, with the creep's desire: the centre tile
    at odd N, the 2 x 2 tiles around the origin at even N. When a stream's creep is caught, x'
    uses the creep's position at contact; the jump to the respawned creep is never learned.

    Args:
        world_size (float): W (px).
        num_creeps (int): C, streams per state.
        resolutions, velocity_resolutions, velocity_range, velocity_tiles: as for
            :class:`PlaceCells`.
    """

    name = "ovc"

    def __init__(
        self,
        world_size: float = 250.0,
        num_creeps: int = 3,
        resolutions: Sequence[int] = PAPER_RESOLUTIONS,
        velocity_resolutions: Sequence[int] | None = None,
        velocity_range: float = 1000.0,
        velocity_tiles: int | None = None,
    ) -> None:
        self.navigation_map = MultiResolutionMap(resolutions, -world_size, world_size)
        self._num_creeps = num_creeps
        self._init_velocity(velocity_resolutions, velocity_range, velocity_tiles)
        tiles, shares = self.navigation_map.corner_tiles(torch.zeros(1, 2, dtype=torch.float64))
        unit = torch.zeros(self.navigation_map.num_features).index_add_(
            0, tiles.reshape(-1), shares.reshape(-1)
        )
        # The origin's tiles and their shares, without repeats: [U] each.
        self._origin_tiles = unit.nonzero().squeeze(-1)
        self._origin_shares = unit[self._origin_tiles]

    @property
    def num_streams(self) -> int:
        """One stream per creep."""
        return self._num_creeps

    @property
    def in_keys(self) -> tuple[str, ...]:
        """Agent, creeps, the step's catch events and board resets."""
        return (keys.AGENT_POSITION, keys.AGENT_VELOCITY, keys.CREEP_POSITION, keys.CREEP_KIND,
                keys.CAUGHT, keys.CONTACT_POSITION, keys.BOARD_RESET)

    def navigation_points(self, state: TensorDictBase) -> torch.Tensor:
        """Agent minus creep for every creep, [B*, C, 2]."""
        agent = state.get(keys.AGENT_POSITION).unsqueeze(-2)
        creeps = state.get(keys.CREEP_POSITION)
        if creeps.shape[-2] != self._num_creeps:
            raise ValueError(
                f"ObjectVectorCells was built for num_creeps={self._num_creeps}, the state has "
                f"{creeps.shape[-2]} creeps"
            )
        return agent - creeps

    def next_navigation_points(
        self, state: TensorDictBase, next_state: TensorDictBase
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The x' of each stream: a caught creep where it was touched; none across a reset."""
        caught = next_state.get(keys.CAUGHT).unsqueeze(-1)
        creep = torch.where(
            caught, next_state.get(keys.CONTACT_POSITION), next_state.get(keys.CREEP_POSITION)
        )
        points = next_state.get(keys.AGENT_POSITION).unsqueeze(-2) - creep
        valid = ~next_state.get(keys.BOARD_RESET).unsqueeze(-1).expand(caught.shape[:-1])
        return points, valid

    def desire(
        self, state: TensorDictBase, desire_by_kind: torch.Tensor,
        aversion_radius: float | None = None, aversion_balance: bool = False,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Each stream's creep's desire on the origin's tiles."""
        value = torch.gather(desire_by_kind, 1, state.get(keys.CREEP_KIND))  # [R, C]
        value = _shape_aversion(value, state, aversion_radius, aversion_balance)
        R, C = value.shape
        tiles = self._origin_tiles.expand(R, C, -1)
        return tiles, value.unsqueeze(-1).to(torch.float32) * self._origin_shares


DESIRE_SOURCES = ("elements", "anticipated")


def _shape_aversion(
    value: torch.Tensor, state: TensorDictBase, radius: float | None, balance: bool
) -> torch.Tensor:
    """Creep desires [R, C] with the agent's aversion options applied.

    ``radius``: aversive creeps (desire < 0) farther than that from the agent count nothing.
    ``balance``: where the aversive desires of a run's creeps sum (in magnitude) beyond its
    positive desires, they are scaled by positive / aversive, so that together they weigh as
    much as the desirable creeps; a run with no positive desire keeps its aversion.
    """
    if radius is not None:
        # Squared distances in float32, the arithmetic of the trainer's lean kernels.
        offset = state.get(keys.CREEP_POSITION) - state.get(keys.AGENT_POSITION).unsqueeze(-2)
        far = (offset * offset).sum(dim=-1) > radius * radius
        value = torch.where((value < 0) & far, torch.zeros_like(value), value)
    if balance:
        positive = torch.zeros(value.shape[:-1], dtype=value.dtype)
        aversive = torch.zeros(value.shape[:-1], dtype=value.dtype)
        for c in range(value.shape[-1]):  # in creep order, as the lean kernels add them
            positive = positive + value[..., c].clamp_min(0)
            aversive = aversive - value[..., c].clamp_max(0)
        scale = torch.where((positive > 0) & (aversive > positive), positive / aversive,
                            torch.ones_like(positive))
        value = torch.where(value < 0, value * scale.unsqueeze(-1), value)
    return value


def _check_desire_source(value: str) -> str:
    if value not in DESIRE_SOURCES:
        raise ValueError(f"desire_source must be one of {DESIRE_SOURCES}, got {value!r}")
    return value
