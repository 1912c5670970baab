"""The neoRL agent's config section and the one function that builds agents from it."""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field

from neorl_torch.agent.ovf import (
    BACKEND_IMPLEMENTATIONS,
    BACKENDS,
    COUPLINGS,
    STEP_SIZES,
    check_device,
    check_numba_backend,
)
from neorl_torch.agent.policy import ANTICIPATIONS, OVF_STORAGES, NeoRLAgent
from neorl_torch.config import (
    ConfigError,
    is_number,
    require_choice,
    require_integer,
    require_range,
    shown,
)
from neorl_torch.envs.config import WaterWorldConfig
from neorl_torch.nres.modalities import Modality, ObjectVectorCells, PlaceCells
from neorl_torch.nres.tile_map import PAPER_RESOLUTIONS

MODALITY_NAMES = ("pc", "ovc")


@dataclass
class AgentConfig:
    """The neoRL agent (docs/design.md, "NRES tile maps" to "Behaviour from desire")."""

    modalities: list[str] = field(default_factory=lambda: ["pc", "ovc"])
    """NRES modalities the agent navigates by: any of "pc" (place cells), "ovc" (object vector)"""
    resolutions: list[int] = field(default_factory=lambda: list(PAPER_RESOLUTIONS))
    """tile map resolutions N (N x N tiles each)"""
    coupling: str = "per-map"
    """"per-map" (each resolution a tabular learner) or "all-maps" (tile coding)"""
    alpha: float = 0.05
    """TD step size"""
    gamma: float = 0.99
    """discount of every OVF, per game step"""
    epsilon: float = 0.02
    """exploration rate: probability of a uniformly random action per step"""
    desire: list[float] = field(default_factory=lambda: [1.0, -1.0])
    """anticipated reward (desire) of a green and of a red creep; where desire is a learned
    anticipated reward (the water maze), the first weights it"""
    anticipation: str = "raw"
    """how a learned anticipated reward becomes desire (modalities that learn it, e.g. on the
    water maze): "raw" (the mean reward on arriving in each tile) or "resolution-max" (divided by
    the largest of its resolution)"""
    velocity_resolutions: list[int] | None = None
    """add a velocity map (speed cells) of the agent's velocity with these resolutions"""
    velocity_range: float = 1000.0
    """the velocity maps cover [-velocity_range, velocity_range]^2 (px/s)"""
    backend: str = "auto"
    """deprecated (the training config's implementation, or NEORL_TORCH_IMPLEMENTATION, picks
    the OVF kernels): auto (the default), numba (the compiled twin) or torch (the reference)"""
    resolution_weights: list[float] | None = None
    """weight of each resolution's OVFs in the desire-weighted sum, in the order of resolutions
    (None: 1 each, the paper's sum)"""
    aversion_radius: float | None = None
    """aversion acts near only: a creep with negative desire counts only while the agent is
    within this distance of it (px; None: everywhere, the paper's rule)"""
    aversion_balance: bool = False
    """aversion never outweighs attraction: where the creeps' negative desires sum beyond the
    positive ones, they are scaled down to match (False: summed as they are, the paper's rule)"""
    replay_batches: int = 0
    """after each batch, learn the last this many batches again, newest first and each backwards
    in time (Dyna-style replay of real transitions; 0: none, the paper's agent)"""
    device: str = "cpu"
    """where the OVF weights live and learn: cpu, or a CUDA device (cuda, cuda:1), where the
    torch reference runs"""
    velocity_tiles: int | None = None
    """option: add a conjunctive map, position tiles crossed with V x V velocity tiles (the OVFs
    still target position tiles; their input tells rest from speed); None: off"""
    step_size: str = "constant"
    """option: "constant" (alpha) or "count" (a (feature, action) row's n-th TD update steps by
    max(alpha, 1/n): sample averages while a tile is new, then alpha)"""
    ovf_storage: str = "auto"
    """layout of the OVF weights: "dense" (every feature's row held from the start), "sparse"
    (only the rows a run has written; the same values, docs/design.md "OVF storage") or "auto"
    (the faster layout: dense for every agent measured so far; sparse halves the recommended
    agent's memory at 0.43-0.81x its speed)"""
    exploration_bonus: float = 0.0
    """option: count-based exploration, adds this times 1 / sqrt(1 + n) to each action's
    desire-weighted value, n the TD updates so far of the state's (feature, action) rows
    (averaged over them); needs step_size "count"; 0: off"""

    def validate(self, where: str = "agent") -> None:
        """Raise :class:`ConfigError` for a bad value."""
        if not self.modalities or any(m not in MODALITY_NAMES for m in self.modalities) \
                or len(set(self.modalities)) != len(self.modalities):
            raise ConfigError(
                f"{where}.modalities must be distinct names from {list(MODALITY_NAMES)}, "
                f"got {shown(self.modalities)}"
            )
        _check_resolutions(f"{where}.resolutions", self.resolutions)
        if self.velocity_resolutions is not None:
            _check_resolutions(f"{where}.velocity_resolutions", self.velocity_resolutions)
        require_choice(f"{where}.coupling", self.coupling, COUPLINGS)
        require_choice(f"{where}.backend", self.backend, BACKENDS)
        if not isinstance(self.device, str) or not (
            self.device == "cpu" or re.fullmatch(r"cuda(:\d+)?", self.device)
        ):
            raise ConfigError(
                f"{where}.device must be 'cpu' or a CUDA device ('cuda', 'cuda:1'), got "
                f"{self.device!r}"
            )
        if self.device != "cpu" and self.backend == "numba":
            raise ConfigError(
                f"{where}.backend='numba' runs on the CPU; {where}.device={self.device!r} needs "
                f"backend 'torch' (or 'auto')"
            )
        require_range(f"{where}.alpha", self.alpha, 0, 1, low_open=True)
        require_range(f"{where}.gamma", self.gamma, 0, 1, high_open=True)
        require_range(f"{where}.epsilon", self.epsilon, 0, 1)
        require_range(f"{where}.velocity_range", self.velocity_range, 0, math.inf, low_open=True)
        if self.resolution_weights is not None and (
            len(self.resolution_weights) != len(self.resolutions)
            or not all(is_number(w) and w >= 0 for w in self.resolution_weights)
        ):
            raise ConfigError(
                f"{where}.resolution_weights must be one number >= 0 per resolution "
                f"({len(self.resolutions)} for resolutions={self.resolutions}), got "
                f"{shown(self.resolution_weights)}"
            )
        require_integer(f"{where}.replay_batches", self.replay_batches, 0)
        if self.aversion_radius is not None:
            require_range(f"{where}.aversion_radius", self.aversion_radius, 0, math.inf,
                          low_open=True, high_open=True)
        require_choice(f"{where}.anticipation", self.anticipation, ANTICIPATIONS)
        if self.velocity_tiles is not None:
            require_integer(f"{where}.velocity_tiles", self.velocity_tiles, 1)
            if self.velocity_tiles > MAX_VELOCITY_TILES:
                raise ConfigError(f"{where}.velocity_tiles must be at most {MAX_VELOCITY_TILES}, "
                                  f"got {self.velocity_tiles}")
        bound = weight_bytes_bound(self)
        if bound > MAX_WEIGHT_BYTES_PER_RUN:
            raise ConfigError(
                f"{where}: resolutions {self.resolutions} with {len(self.modalities)} "
                f"modalities would hold up to {bound / 1e9:,.3g} GB of OVF weights a run; at most "
                f"{MAX_WEIGHT_BYTES_PER_RUN / 1e9:.3g} GB (fewer or coarser resolutions)"
            )
        require_choice(f"{where}.step_size", self.step_size, STEP_SIZES)
        require_choice(f"{where}.ovf_storage", self.ovf_storage, OVF_STORAGES)
        require_range(f"{where}.exploration_bonus", self.exploration_bonus, 0, math.inf,
                      high_open=True)
        if self.exploration_bonus and self.step_size != "count":
            raise ConfigError(
                f"{where}.exploration_bonus={self.exploration_bonus!r} reads the update counts "
                f"that {where}.step_size 'count' keeps, got step_size={self.step_size!r}"
            )
        if len(self.desire) != 2 or not all(is_number(d) for d in self.desire):
            raise ConfigError(
                f"{where}.desire must be two numbers (green, red), got {shown(self.desire)}"
            )


#: Most tiles a side of one resolution: a map of n x n tiles holds n^4 x 4 OVF weights a run
#: (per-map coupling; 64: 268 MB), and past 64 a tile of the 250 px world is narrower than 4 px.
MAX_RESOLUTION = 64
#: Most velocity tiles a side of the conjunctive map (5: 38.5 MB of weights a run).
MAX_VELOCITY_TILES = 16
#: Most bytes of OVF weights one run may hold, by :func:`weight_bytes_bound`.
MAX_WEIGHT_BYTES_PER_RUN = 8 * 2**30


def _check_resolutions(name: str, values: list[int]) -> None:
    if not values or any(not isinstance(n, int) or isinstance(n, bool) or n < 1
                         for n in values) or len(set(values)) != len(values):
        raise ConfigError(f"{name} must be distinct positive integers, got {shown(values)}")
    if max(values) > MAX_RESOLUTION:
        n = max(values)
        raise ConfigError(
            f"{name} must be at most {MAX_RESOLUTION} tiles a side, got {n} (its map alone "
            f"would hold {n**4 * 4 * 4 / 1e9:,.3g} GB of weights a run)"
        )


def weight_bytes_bound(agent: AgentConfig) -> int:
    """An upper bound of one run's OVF weight bytes, without building anything.

    Every modality's features (its maps' tiles, with the conjunctive velocity map V^2 times
    its position tiles and the velocity maps) times the navigation map's OVFs (the tiles of its
    resolutions), times 4 actions and 4 bytes: per-map coupling holds less.
    """
    tiles = sum(n * n for n in agent.resolutions)
    features = tiles * (1 + (agent.velocity_tiles or 0) ** 2)
    features += sum(n * n for n in agent.velocity_resolutions or [])
    return len(agent.modalities) * features * tiles * 4 * 4


def self_motion(agent: AgentConfig) -> dict[str, object]:
    """The agent config's velocity-map options, as keyword arguments of a modality."""
    return {
        "velocity_resolutions": agent.velocity_resolutions,
        "velocity_range": agent.velocity_range,
        "velocity_tiles": agent.velocity_tiles,
    }


def build_modalities(agent: AgentConfig, world: WaterWorldConfig) -> list[Modality]:
    """The modalities an agent config names, sized for the world."""
    common = {"world_size": world.world_size, "resolutions": agent.resolutions,
              **self_motion(agent)}
    made = []
    for name in agent.modalities:
        if name == "pc":
            made.append(PlaceCells(**common))
        elif name == "ovc":
            made.append(ObjectVectorCells(num_creeps=world.num_creeps, **common))
        else:  # validated in AgentConfig; kept for new names added there
            raise ValueError(f"unknown modality {name!r}")
    return made


def build_agent(
    agent: AgentConfig,
    run_ids: Sequence[int],
    seed: int,
    world: WaterWorldConfig | None = None,
    modalities: Sequence[Modality] | None = None,
    implementation: str | None = None,
) -> NeoRLAgent:
    """R = len(run_ids) neoRL agents as the config describes: the one place agents are built.

    Args:
        agent: the config.
        run_ids: the runs; run r draws from (seed, run_ids[r]).
        seed: the agents' seed.
        world: the WaterWorld the config's ``modalities`` are sized for.
        modalities: modalities to navigate by instead of the config's (e.g. the water maze's
            place cells or latent maps); then ``world`` is not read.
        implementation: ``"compiled"`` or ``"reference"`` (:mod:`neorl_torch.compiled`; None:
            the process default); the config's deprecated ``backend``, where it is not "auto",
            decides instead.
    """
    if agent.backend != "auto":
        check_numba_backend(agent.backend, check_device(agent.device))
        implementation = BACKEND_IMPLEMENTATIONS[agent.backend]
    if modalities is None:
        if world is None:
            raise ValueError("build_agent needs a world to size the config's modalities, got none")
        modalities = build_modalities(agent, world)
    return NeoRLAgent(
        modalities,
        num_runs=len(run_ids),
        coupling=agent.coupling,
        alpha=agent.alpha,
        gamma=agent.gamma,
        epsilon=agent.epsilon,
        desire=agent.desire,
        seed=seed,
        run_ids=list(run_ids),
        implementation=implementation,
        resolution_weights=agent.resolution_weights,
        aversion_radius=agent.aversion_radius,
        replay_batches=agent.replay_batches,
        aversion_balance=agent.aversion_balance,
        anticipation=agent.anticipation,
        device=agent.device,
        step_size=agent.step_size,
        exploration_bonus=agent.exploration_bonus,
        ovf_storage=agent.ovf_storage,
    )


