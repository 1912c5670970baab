"""The WaterWorld rules, once, for B independent worlds simulated together on pymunk.

Every face of the environment (Gymnasium single and vector envs, the torchrl batched env) is a thin
wrapper over :class:`WaterWorldEngine`. The engine keeps all B worlds in **one** pymunk space, each
world at its own origin on a grid far enough apart that no body of one world can touch a body or
wall of another. pymunk integrates the bodies (``p += v * dt``) and detects every contact (disc
against disc, disc against wall) in one C call per phase; the engine reads and writes all bodies
with ``pymunk.batch`` and applies WaterWorld's responses (wall clamp, creep reflection with jitter,
catch and respawn) as array operations. No Python code runs per body and step, only per event
(a catch or a board reset), which is rare.

That pymunk space is the readable reference. By default (``implementation="compiled"``, see
:mod:`neorl_torch.compiled`) the same rules run in its compiled twin, two loops that do pymunk's
arithmetic for this setup exactly (positions ``p + v dt``, the disc and wall-capsule overlap
tests), so no pymunk space is built or stepped; the result is the same to the bit, which the tests
check by stepping both side by side (:mod:`neorl_torch.envs._engine_kernels`).

Coordinates handed out are *local* to each world: pixels, origin top-left, x right, y down.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymunk
import pymunk.batch as pmb

from neorl_torch.compiled import from_alias, resolve
from neorl_torch.envs import _engine_kernels as _kernels
from neorl_torch.envs import render
from neorl_torch.envs.config import WaterWorldConfig

#: Unit vector of each action (rows): 0=N (-y), 1=S (+y), 2=E (+x), 3=W (-x).
ACTION_DIRECTIONS = np.array([[0.0, -1.0], [0.0, 1.0], [1.0, 0.0], [-1.0, 0.0]])
NUM_ACTIONS = 4
ACTION_NAMES = ("N", "S", "E", "W")

#: How the engine integrates and detects contacts (see ``WaterWorldEngine``).
PHYSICS = ("numba", "pymunk")
#: The deprecated ``physics`` names and the implementation each means.
_PHYSICS_MEANS = {"numba": "compiled", "pymunk": "reference"}

_SQRT2 = math.sqrt(2.0)

#: Creep kinds (the values of ``creep_kind``).
KIND_GREEN = 0
KIND_RED = 1

#: Worlds per row of the grid that lays out a batch in the shared pymunk space. Fixed, so that a
#: world's placement (and therefore its floating-point arithmetic) depends on its id alone.
_GRID_COLUMNS = 16

#: World ids lie in 0..MAX_WORLD_ID - 1: a world's place in the shared space grows with its id,
#: and far from the origin float64 coordinates would lose the precision the physics needs.
MAX_WORLD_ID = 2**20

# Wall sides, in the order of the wall-contact columns: x low, x high, y low, y high.
_LEFT, _RIGHT, _TOP, _BOTTOM = range(4)

# Collision categories: creeps ignore each other, walls only meet discs.
_CAT_AGENT, _CAT_CREEP, _CAT_WALL = 0b001, 0b010, 0b100

# The three pymunk steps of one WaterWorld step.
_PHASE_AGENT, _PHASE_CONTACT, _PHASE_CREEPS = range(3)

_BODY_FLAGS = pmb.BodyFields.POSITION | pmb.BodyFields.VELOCITY
_ARBITER_FLAGS = pmb.ArbiterFields.BODY_A_ID | pmb.ArbiterFields.BODY_B_ID


@dataclass
class StepEvents:
    """What happened in one step of B worlds with C creeps each.

    Attributes:
        reward (ndarray, [B] float64): reward received in the step.
        caught (ndarray, [B, C] bool): creep slot c was caught (and has been replaced).
        contact_position (ndarray, [B, C, 2] float64): every creep's position (px, local) at the
            moment of the catch test, before respawns and creep motion; for a caught creep this is
            where it was when the agent touched it.
        contact_kind (ndarray, [B, C] int64): every creep's kind at the catch test (the kind of a
            caught creep, not of its replacement).
        board_reset (ndarray, [B] bool): no green creep was left, so the board was reset.
    """

    reward: np.ndarray
    caught: np.ndarray
    contact_position: np.ndarray
    contact_kind: np.ndarray
    board_reset: np.ndarray


class WaterWorldEngine:
    """B independent allocentric WaterWorlds, stepped together (rules: docs/design.md).

    Args:
        config (WaterWorldConfig): the world's parameters, shared by all worlds.
        num_worlds (int): B, the number of independent worlds.
        seed (int, optional): seed of the batch; world b draws from ``SeedSequence(seed,
            spawn_key=(world_ids[b],))``. ``None`` draws fresh entropy.
        world_ids (sequence of int, optional): the id of each world, defaults to ``0..B-1``. World b
            of a batch equals a single world (B = 1) whose id is ``world_ids[b]``, bit for bit.
        implementation (str, optional): ``"compiled"`` steps the worlds in compiled loops that
            do pymunk's arithmetic exactly (:mod:`neorl_torch.envs._engine_kernels`);
            ``"reference"`` runs the same rules on a pymunk space, the reference the tests hold
            the loops to. Both give the same bits. None: the process default
            (:mod:`neorl_torch.compiled`, ``"compiled"`` unless set otherwise).
        physics (str, optional): deprecated alias: ``"numba"`` (compiled) or ``"pymunk"``
            (reference). ``engine.physics`` names the one the engine runs.

    State (all float64, local pixel coordinates): ``agent_position`` [B, 2], ``agent_velocity``
    [B, 2] (px/s), ``creep_position`` [B, C, 2], ``creep_velocity`` [B, C, 2] (px/s),
    ``creep_kind`` [B, C] (int64). Call :meth:`reset` before the first :meth:`step`.
    """

    def __init__(
        self,
        config: WaterWorldConfig | None = None,
        num_worlds: int = 1,
        seed: int | None = None,
        world_ids: np.ndarray | list[int] | None = None,
        physics: str | None = None,
        implementation: str | None = None,
    ) -> None:
        self.config = config if config is not None else WaterWorldConfig()
        implementation = resolve(from_alias(implementation, "physics", physics, _PHYSICS_MEANS))
        self.implementation = implementation
        self.physics = physics = "numba" if implementation == "compiled" else "pymunk"
        if not isinstance(num_worlds, (int, np.integer)) or isinstance(num_worlds, bool) \
                or num_worlds < 1:
            raise ValueError(f"num_worlds must be an integer >= 1, got num_worlds={num_worlds!r}")
        self.num_worlds = B = int(num_worlds)
        C = self.num_creeps = self.config.num_creeps
        if world_ids is None:
            world_ids = np.arange(B)
        world_ids = np.asarray(world_ids)
        if world_ids.shape != (B,) or world_ids.dtype.kind not in "iu" or (world_ids < 0).any() \
                or (world_ids >= MAX_WORLD_ID).any():
            raise ValueError(
                f"world_ids must be {B} non-negative integers below {MAX_WORLD_ID} (one per "
                f"world), got world_ids={world_ids.tolist() if world_ids.ndim else world_ids!r}"
            )
        ids, counts = np.unique(world_ids, return_counts=True)
        if (counts > 1).any():
            # Worlds are laid out in the shared space by id: two worlds with one id would be one
            # place, their bodies touching each other.
            raise ValueError(
                f"world_ids must be distinct (each id is one place in the shared space), got "
                f"{world_ids.tolist()} with {ids[counts > 1].tolist()} more than once"
            )
        self.world_ids = world_ids.astype(np.int64)

        cfg = self.config
        W, r = cfg.world_size, cfg.radius
        self._lo = r  # lowest centre coordinate a body may take (px)
        self._hi = W - r  # highest centre coordinate a body may take (px)
        self._spawn_lo, self._spawn_hi = 1.5 * r, W - 1.5 * r

        # Walls are capsules thicker than any one-step displacement, so no disc can tunnel
        # through; their inner faces lie on the world's edges.
        max_step = max(cfg.max_agent_speed, cfg.creep_max_speed) * cfg.dt
        thickness = max(W, 2.0 * max_step)
        spacing = W + 4.0 * thickness + 4.0 * r
        ids = self.world_ids
        self._origin = np.stack(
            [(ids % _GRID_COLUMNS) * spacing, (ids // _GRID_COLUMNS) * spacing], axis=-1
        ).astype(np.float64)  # [B, 2] global position of each world's top-left corner
        self._origin_xy = self._origin.tolist()  # the same, as Python floats (for _spawn)
        self._lo_global = self._origin + self._lo  # [B, 2]
        self._hi_global = self._origin + self._hi  # [B, 2]

        # The wall capsules' axis lines (their inner faces lie on the world's edges), for the
        # compiled step: low and high wall per axis, global px, computed as pymunk gets them.
        self._wall_lo = self._origin + (-thickness)
        self._wall_hi = self._origin + (W + thickness)
        self._wall_reach2 = (r + thickness) * (r + thickness)
        self._catch_reach2 = (r + r) * (r + r)
        if physics == "pymunk":
            self._build_space(thickness)
        else:
            self._num_records = B * (1 + C)

        # Body records in pymunk's iteration order, [B, 1 + C, 4]: (x, y, vx, vy), global
        # coordinates; record 0 of a world is its agent, records 1..C its creeps.
        # pymunk also iterates the 4 static wall bodies, after the discs; their records stay zero.
        records = (self._num_records + 4, 4)
        self._send_records = np.zeros(records)  # records handed to pymunk for one phase
        self._moved_records = np.zeros(records)  # records pymunk hands back after the phase
        self._bodies = np.zeros((B, 1 + C, 4))
        self._send = self._send_records[: self._num_records].reshape(B, 1 + C, 4)
        self._moved = self._moved_records[: self._num_records].reshape(B, 1 + C, 4)
        self._creep_direction = np.zeros((B, C, 2))  # unit vectors
        self._creep_speed = np.zeros((B, C))  # px/s
        self._creep_jitter = np.zeros((B, C))  # in [0, 1)
        self._creep_kind = np.zeros((B, C), dtype=np.int64)
        self._kind_reward = np.array([cfg.green_reward, cfg.red_reward])
        self._has_reset = False
        self.seed(seed)

    # ------------------------------------------------------------------ construction
    def _build_space(self, thickness: float) -> None:
        B, C, W = self.num_worlds, self.num_creeps, self.config.world_size
        r, T = self.config.radius, thickness
        space = pymunk.Space()
        # Keep an arbiter only for the step in which its shapes touch: the arbiters read after a
        # step are then exactly that step's contacts (the default, 3, also reports pairs that
        # touched in the two steps before).
        space.collision_persistence = 1
        agent_filter = pymunk.ShapeFilter(categories=_CAT_AGENT, mask=_CAT_CREEP | _CAT_WALL)
        creep_filter = pymunk.ShapeFilter(categories=_CAT_CREEP, mask=_CAT_AGENT | _CAT_WALL)
        wall_filter = pymunk.ShapeFilter(categories=_CAT_WALL, mask=_CAT_AGENT | _CAT_CREEP)
        # One static body per side, so a contact's body id says which side was hit.
        wall_bodies = [pymunk.Body(body_type=pymunk.Body.STATIC) for _ in range(4)]
        space.add(*wall_bodies)
        self._pymunk_bodies = []
        for b in range(B):
            ox, oy = self._origin[b]
            for slot in range(1 + C):
                # Dynamic bodies carrying sensor discs: pymunk integrates their positions and
                # reports overlaps, but never pushes them (responses are WaterWorld's own).
                body = pymunk.Body(1.0, math.inf)
                body.position = (ox + W / 2, oy + W / 2)
                disc = pymunk.Circle(body, r)
                disc.sensor = True
                disc.filter = agent_filter if slot == 0 else creep_filter
                space.add(body, disc)
                self._pymunk_bodies.append(body)
            ends = {
                _LEFT: ((-T, -T), (-T, W + T)),
                _RIGHT: ((W + T, -T), (W + T, W + T)),
                _TOP: ((-T, -T), (W + T, -T)),
                _BOTTOM: ((-T, W + T), (W + T, W + T)),
            }
            for side, (a, e) in ends.items():
                wall = pymunk.Segment(
                    wall_bodies[side], (ox + a[0], oy + a[1]), (ox + e[0], oy + e[1]), T
                )
                wall.sensor = True
                wall.filter = wall_filter
                space.add(wall)
        self._space = space

        # Map pymunk body ids to codes: body record index, or NB + side for a wall.
        nb = B * (1 + C)
        probe = pmb.Buffer()
        pmb.get_space_bodies(space, pmb.BodyFields.BODY_ID, probe)
        order = np.frombuffer(probe.int_buf(), dtype=np.uintp).copy()
        all_ids = np.array([body.id for body in self._pymunk_bodies + wall_bodies], dtype=np.uintp)
        # The record layout [B, 1 + C] relies on pymunk iterating the discs' bodies in insertion
        # order, then the static ones.
        assert np.array_equal(order, all_ids), "pymunk changed its body iteration order"
        codes = np.arange(nb + 4)
        sort = np.argsort(all_ids)
        self._sorted_ids, self._sorted_codes = all_ids[sort], codes[sort]
        self._num_records = nb
        self._body_buffer = pmb.Buffer()
        self._arbiter_buffer = pmb.Buffer()
        self._set_buffer = pmb.Buffer()

    # ------------------------------------------------------------------ seeding and reset
    def seed(self, seed: int | None) -> None:
        """Reseed every world: world b draws from ``SeedSequence(seed, spawn_key=(id_b,))``."""
        if seed is not None and (
            not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0
        ):
            raise ValueError(f"seed must be a non-negative integer or None, got seed={seed!r}")
        entropy = np.random.SeedSequence(seed).entropy
        self._rngs = [
            np.random.Generator(
                np.random.PCG64(np.random.SeedSequence(entropy, spawn_key=(int(i),)))
            )
            for i in self.world_ids
        ]

    def stream_states(self, mask: np.ndarray) -> list[dict]:
        """The random streams' states of the worlds in bool mask [B], in world order."""
        return [self._rngs[b].bit_generator.state for b in np.flatnonzero(mask)]

    def set_stream_states(self, mask: np.ndarray, states: list[dict]) -> None:
        """Put back :meth:`stream_states` of the same mask."""
        for b, state in zip(np.flatnonzero(mask), states, strict=True):
            self._rngs[b].bit_generator.state = state

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Start worlds afresh: agent at the centre at rest, every creep newly spawned.

        Args:
            mask (ndarray, [B] bool, optional): worlds to reset; all when ``None``.
        """
        if mask is None:
            worlds = np.arange(self.num_worlds)
        else:
            mask = np.asarray(mask, dtype=bool).reshape(-1)
            if mask.shape != (self.num_worlds,):
                raise ValueError(
                    f"reset mask must have shape ({self.num_worlds},), got shape {mask.shape}"
                )
            worlds = np.flatnonzero(mask)
        for b in worlds:
            self._reset_board(int(b))
        self._has_reset = self._has_reset or mask is None or bool(mask.all())

    def _reset_board(self, b: int) -> None:
        centre = self._origin[b] + self.config.world_size / 2
        self._bodies[b, 0, :2] = centre
        self._bodies[b, 0, 2:] = 0.0
        for c in range(self.num_creeps):
            self._spawn(b, c)

    def _spawn(self, b: int, c: int) -> None:
        """Replace creep c of world b by a fresh one (kind, position, direction, speed, jitter)."""
        # Python floats (float64 arithmetic, the same bits as on arrays): a catch costs a few
        # microseconds, and chasing agents catch about one creep per step in every 25 worlds.
        cfg = self.config
        u0, u1, u2, u3, u4, u5, u6 = self._rngs[b].random(7).tolist()
        lo, span = self._spawn_lo, self._spawn_hi - self._spawn_lo
        dx = (-1.0 if u3 < 0.5 else 1.0) / _SQRT2
        dy = (-1.0 if u4 < 0.5 else 1.0) / _SQRT2
        speed = u5 * cfg.creep_max_speed
        ox, oy = self._origin_xy[b]
        self._creep_kind[b, c] = KIND_GREEN if u0 < cfg.green_probability else KIND_RED
        self._creep_direction[b, c] = (dx, dy)
        self._creep_speed[b, c] = speed
        self._creep_jitter[b, c] = u6
        self._bodies[b, 1 + c] = (ox + (lo + span * u1), oy + (lo + span * u2), dx * speed,
                                  dy * speed)

    # ------------------------------------------------------------------ stepping
    def step(self, actions: np.ndarray) -> StepEvents:
        """Advance every world by one step of dt game seconds.

        Args:
            actions (array-like, [B] int): one action per world, 0=N, 1=S, 2=E, 3=W.

        Returns:
            StepEvents: rewards and events of the step. The state attributes hold the new state.

        Raises:
            RuntimeError: if :meth:`reset` was never called for all worlds.
            ValueError: for a badly shaped, non-integer, NaN or out-of-range action; the worlds are
                left unchanged.
        """
        if not self._has_reset:
            raise RuntimeError("call reset() before step()")
        actions = self.validate_actions(actions)
        if self.physics == "numba":
            return self._step_compiled(actions)
        cfg = self.config
        bodies = self._bodies
        agents = bodies[:, 0]  # [B, 4] view
        creeps = bodies[:, 1:]  # [B, C, 4] view

        # 1. The agent's thrust: velocity grows by a fixed amount per step (PLE's rule).
        agents[:, 2:] += ACTION_DIRECTIONS[actions] * cfg.agent_acceleration

        # 2. The agent moves (creeps held still); a wall stops it on the bound.
        send = self._send
        send[:] = bodies
        send[:, 1:, 2:] = 0.0
        wall_hits, _ = self._advance(_PHASE_AGENT)
        agent_wall = wall_hits[:, 0]  # [B, 4]
        moved = self._moved[:, 0, :2]
        # pymunk reports a wall only on strict overlap; the rule (p' >= W - r, p' <= r) also stops
        # an agent whose centre lands exactly on the bound, which only equality can tell.
        hit_hi = agent_wall[:, [_RIGHT, _BOTTOM]] | (moved == self._hi_global)  # [B, 2] per axis
        hit_lo = agent_wall[:, [_LEFT, _TOP]] | (moved == self._lo_global)
        agents[:, :2] = np.where(hit_hi, self._hi_global, np.where(hit_lo, self._lo_global, moved))
        agents[:, 2:] = np.where(hit_hi | hit_lo, 0.0, agents[:, 2:] * cfg.agent_damping)

        # 3. Catches: every creep whose disc overlaps the agent's (centres closer than 2 r), tested
        # at rest on the agent's final position (after the wall clamp).
        send[:, 0, :2] = agents[:, :2]
        send[:, 0, 2:] = 0.0
        _, caught = self._advance(_PHASE_CONTACT)
        contact_position = creeps[:, :, :2] - self._origin[:, None, :]
        contact_kind = self._creep_kind.copy()
        reward = (self._kind_reward[contact_kind] * caught).sum(axis=1)
        for b, c in zip(*np.nonzero(caught), strict=True):
            self._spawn(int(b), int(c))
        board_reset = ~(self._creep_kind == KIND_GREEN).any(axis=1)
        for b in np.flatnonzero(board_reset):
            self._reset_board(int(b))

        # 4. The creeps move; the agent is held still.
        send[:] = bodies
        send[:, 0, 2:] = 0.0
        wall_hits, _ = self._advance(_PHASE_CREEPS)
        creep_wall = wall_hits[:, 1:]  # [B, C, 4]
        moved = self._moved[:, 1:, :2]
        # A creep reflects when it would pass W - r (strict, as pymunk's overlap) or fall to <= r
        # (equality included, which pymunk's strict overlap misses).
        hit_hi = creep_wall[..., [_RIGHT, _BOTTOM]]  # [B, C, 2]
        hit_lo = creep_wall[..., [_LEFT, _TOP]] | (moved == self._lo_global[:, None])
        creeps[:, :, :2] = np.where(
            hit_hi, self._hi_global[:, None], np.where(hit_lo, self._lo_global[:, None], moved)
        )
        bounced = hit_hi | hit_lo  # [B, C, 2]
        if bounced.any():
            # Only the creeps that bounced are touched, so no world's arithmetic depends on
            # what happens in another world.
            b, c = np.nonzero(bounced.any(axis=-1))
            jitter = self._creep_jitter[b, c, None]
            direction = self._creep_direction[b, c]
            direction = np.where(bounced[b, c], -direction * (1.0 + 0.5 * jitter), direction)
            direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
            self._creep_direction[b, c] = direction
            creeps[b, c, 2:] = direction * self._creep_speed[b, c, None]

        return StepEvents(
            reward=reward,
            caught=caught,
            contact_position=contact_position,
            contact_kind=contact_kind,
            board_reset=board_reset,
        )

    def _step_compiled(self, actions: np.ndarray) -> StepEvents:
        """:meth:`step` with validated actions, in the compiled loops (same rules, same bits)."""
        cfg = self.config
        B, C = self.num_worlds, self.num_creeps
        caught = np.empty((B, C), dtype=bool)
        contact_position = np.empty((B, C, 2))
        contact_kind = np.empty((B, C), dtype=np.int64)
        reward = np.empty(B)
        no_green = np.empty(B, dtype=bool)
        catches = _kernels.agent_phase(
            self._bodies, actions, ACTION_DIRECTIONS, cfg.agent_acceleration, cfg.agent_damping,
            cfg.dt, self._lo_global, self._hi_global, self._wall_lo, self._wall_hi,
            self._wall_reach2, self._catch_reach2, self._origin, self._creep_kind,
            self._kind_reward, caught, contact_position, contact_kind, reward, no_green,
        )
        if catches:
            board_reset = self._respawn(caught)
        else:
            # Nothing respawned: the boards to reset are those that had no green to begin with.
            board_reset = no_green
            if board_reset.any():
                for b in np.flatnonzero(board_reset):
                    self._reset_board(int(b))
        _kernels.creep_phase(
            self._bodies, cfg.dt, self._lo_global, self._hi_global, self._wall_lo, self._wall_hi,
            self._wall_reach2, self._creep_direction, self._creep_speed, self._creep_jitter,
        )
        return StepEvents(
            reward=reward,
            caught=caught,
            contact_position=contact_position,
            contact_kind=contact_kind,
            board_reset=board_reset,
        )

    def _respawn(self, caught: np.ndarray) -> np.ndarray:
        """Replace the caught creeps, then reset every board left without a green creep."""
        for b, c in zip(*np.nonzero(caught), strict=True):
            self._spawn(int(b), int(c))
        board_reset = ~(self._creep_kind == KIND_GREEN).any(axis=1)
        for b in np.flatnonzero(board_reset):
            self._reset_board(int(b))
        return board_reset

    def _advance(self, phase: int) -> tuple[np.ndarray, np.ndarray]:
        """One pymunk step of dt with the records in ``self._send``; returns the phase's contacts.

        Args:
            phase (int): ``_PHASE_AGENT`` (agents move), ``_PHASE_CONTACT`` (nothing moves: a pure
                contact test) or ``_PHASE_CREEPS`` (creeps move).

        Returns:
            wall_hits (ndarray, [B, 1 + C, 4] bool): a moving body touches the wall of each side.
            creep_hits (ndarray, [B, C] bool): in the contact phase, creep touches its agent.
        """
        B, C = self.num_worlds, self.num_creeps
        self._set_buffer.set_float_buf(self._send_records.reshape(-1))
        pmb.set_space_bodies(self._space, _BODY_FLAGS, self._set_buffer)
        self._space.step(self.config.dt)
        if phase != _PHASE_CONTACT:
            buf = self._body_buffer
            buf.clear()
            pmb.get_space_bodies(self._space, _BODY_FLAGS, buf)
            self._moved_records[:] = np.frombuffer(buf.float_buf(), dtype=np.float64).reshape(-1, 4)

        arb = self._arbiter_buffer
        arb.clear()
        pmb.get_space_arbiters(self._space, _ARBITER_FLAGS, arb)
        pair_ids = np.frombuffer(arb.int_buf(), dtype=np.uintp)
        wall_hits = np.zeros((B, 1 + C, 4), dtype=bool)
        creep_hits = np.zeros((B, C), dtype=bool)
        if pair_ids.size:
            codes = self._sorted_codes[np.searchsorted(self._sorted_ids, pair_ids)].reshape(-1, 2)
            low, high = codes.min(axis=1), codes.max(axis=1)
            nb = self._num_records
            walls = high >= nb
            world, slot = np.divmod(low, 1 + C)
            if phase == _PHASE_CONTACT:
                # Pairs of discs are always agent (low record) and creep (high record) of one world.
                sel = ~walls
                creep_hits[world[sel], high[sel] % (1 + C) - 1] = True
            else:
                # Bodies at rest lie within bounds; only the moving ones can meet a wall.
                sel = walls & ((slot > 0) if phase == _PHASE_CREEPS else (slot == 0))
                wall_hits[world[sel], slot[sel], high[sel] - nb] = True
        return wall_hits, creep_hits

    def validate_actions(self, actions: object) -> np.ndarray:
        """Check an action batch and return it as int64 [B]; raise ``ValueError`` if it is bad."""
        a = np.asarray(actions)
        B = self.num_worlds
        if a.dtype == np.int64 and a.shape == (B,) and _kernels.actions_in_range(a, NUM_ACTIONS):
            return a  # the common case, checked in one compiled pass
        if a.shape != (B,):
            raise ValueError(
                f"actions must have shape ({B},), one per world, got shape {tuple(a.shape)}"
            )
        if a.dtype.kind == "f":
            if not np.isfinite(a).all():
                bad = np.flatnonzero(~np.isfinite(a))
                raise ValueError(
                    f"actions must be finite, got {a[bad].tolist()} at worlds {bad.tolist()}"
                )
            if (a != np.round(a)).any():
                bad = np.flatnonzero(a != np.round(a))
                raise ValueError(
                    f"actions must be integers in 0..3, got {a[bad].tolist()} "
                    f"at worlds {bad.tolist()}"
                )
        elif a.dtype.kind not in "iu":
            # bool too: True is no action name, and taking it as 1 (S) would hide a bug.
            raise ValueError(f"actions must be integers in 0..3, got dtype {a.dtype}")
        bad = np.flatnonzero((a < 0) | (a >= NUM_ACTIONS))
        if bad.size:
            raise ValueError(
                f"actions must be in 0..3 (0=N, 1=S, 2=E, 3=W), got {a[bad].tolist()} "
                f"at worlds {bad.tolist()}"
            )
        return a.astype(np.int64, copy=False)

    # ------------------------------------------------------------------ state access
    @property
    def agent_position(self) -> np.ndarray:
        """[B, 2] agent centres (px, local)."""
        return self._bodies[:, 0, :2] - self._origin

    @property
    def agent_velocity(self) -> np.ndarray:
        """[B, 2] agent velocities (px/s)."""
        return self._bodies[:, 0, 2:].copy()

    @property
    def creep_position(self) -> np.ndarray:
        """[B, C, 2] creep centres (px, local)."""
        return self._bodies[:, 1:, :2] - self._origin[:, None, :]

    @property
    def creep_velocity(self) -> np.ndarray:
        """[B, C, 2] creep velocities (px/s)."""
        return self._bodies[:, 1:, 2:].copy()

    @property
    def creep_kind(self) -> np.ndarray:
        """[B, C] creep kinds, KIND_GREEN (0) or KIND_RED (1)."""
        return self._creep_kind.copy()

    def observation(self) -> np.ndarray:
        """The flat observation, float32 [B, 4 + 5 C].

        Layout per world: agent x, y (px), vx, vy (px/s); then for each creep x, y (px), vx, vy
        (px/s), kind (+1 green, -1 red).
        """
        B, C = self.num_worlds, self.num_creeps
        obs = np.empty((B, 4 + 5 * C), dtype=np.float32)
        obs[:, 0:2] = self._bodies[:, 0, :2] - self._origin
        obs[:, 2:4] = self._bodies[:, 0, 2:]
        per_creep = obs[:, 4:].reshape(B, C, 5)
        per_creep[..., 0:2] = self._bodies[:, 1:, :2] - self._origin[:, None, :]
        per_creep[..., 2:4] = self._bodies[:, 1:, 2:]
        per_creep[..., 4] = 1.0 - 2.0 * self._creep_kind
        return obs

    def state_dict(self) -> dict:
        """Everything that determines the worlds' future: bodies, creep motion, random streams."""
        return {
            "bodies": self._bodies.copy(),
            "creep_direction": self._creep_direction.copy(),
            "creep_speed": self._creep_speed.copy(),
            "creep_jitter": self._creep_jitter.copy(),
            "creep_kind": self._creep_kind.copy(),
            "rng": [rng.bit_generator.state for rng in self._rngs],
            "has_reset": self._has_reset,
            "world_ids": self.world_ids.copy(),
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`; the engine must have the same config and world ids."""
        if not np.array_equal(state["world_ids"], self.world_ids):
            raise ValueError(
                f"engine state is for world_ids {state['world_ids'].tolist()}, this engine has "
                f"{self.world_ids.tolist()}"
            )
        if state["bodies"].shape != self._bodies.shape:
            raise ValueError(
                f"engine state holds bodies {state['bodies'].shape}, this engine "
                f"{self._bodies.shape} (different num_creeps?)"
            )
        self._bodies[:] = state["bodies"]
        self._creep_direction[:] = state["creep_direction"]
        self._creep_speed[:] = state["creep_speed"]
        self._creep_jitter[:] = state["creep_jitter"]
        self._creep_kind[:] = state["creep_kind"]
        for rng, rng_state in zip(self._rngs, state["rng"], strict=True):
            rng.bit_generator.state = rng_state
        self._has_reset = bool(state["has_reset"])

    def render(self, world: int = 0, size: int | None = None) -> np.ndarray:
        """An RGB frame of one world, [size, size, 3] uint8; ``size`` defaults to world_size px."""
        W = self.config.world_size
        size = math.ceil(W) if size is None else int(size)
        centres = np.concatenate([self.creep_position[world], self.agent_position[world][None]])
        kinds = [render.GREEN if k == KIND_GREEN else render.RED for k in self._creep_kind[world]]
        colours = np.array([*kinds, render.AGENT], dtype=np.uint8)
        return render.draw_discs(size, size / W, centres, self.config.radius, colours)

    def set_agent(self, world: int, position: tuple[float, float],
                  velocity: tuple[float, float] = (0.0, 0.0)) -> None:
        """Place world ``world``'s agent (local px) with a velocity (px/s); for tests and demos."""
        self._check_point("position", position)
        self._bodies[world, 0, :2] = self._origin[world] + np.asarray(position, dtype=np.float64)
        self._bodies[world, 0, 2:] = np.asarray(velocity, dtype=np.float64)

    def set_creep(self, world: int, slot: int, position: tuple[float, float],
                  direction: tuple[float, float] = (1.0, 0.0), speed: float = 0.0,
                  kind: int = KIND_GREEN, jitter: float = 0.0) -> None:
        """Place creep ``slot`` of world ``world``, direction normalised; for tests and demos."""
        self._check_point("position", position)
        d = np.asarray(direction, dtype=np.float64)
        norm = float(np.linalg.norm(d))
        if not math.isfinite(norm) or norm == 0:
            raise ValueError(
                f"direction must be a non-zero finite vector, got direction={direction!r}"
            )
        if kind not in (KIND_GREEN, KIND_RED):
            raise ValueError(f"kind must be KIND_GREEN (0) or KIND_RED (1), got kind={kind!r}")
        if not 0 <= jitter < 1:
            raise ValueError(f"jitter must be in [0, 1), got jitter={jitter!r}")
        if not speed >= 0:
            raise ValueError(f"speed must be >= 0, got speed={speed!r}")
        d = d / norm
        self._creep_direction[world, slot] = d
        self._creep_speed[world, slot] = speed
        self._creep_jitter[world, slot] = jitter
        self._creep_kind[world, slot] = kind
        position = np.asarray(position, dtype=np.float64)
        self._bodies[world, 1 + slot, :2] = self._origin[world] + position
        self._bodies[world, 1 + slot, 2:] = d * speed

    def _check_point(self, name: str, point: tuple[float, float]) -> None:
        p = np.asarray(point, dtype=np.float64)
        if p.shape != (2,) or not np.isfinite(p).all():
            raise ValueError(f"{name} must be two finite numbers (px), got {name}={point!r}")
        if (p < self._lo).any() or (p > self._hi).any():
            raise ValueError(
                f"{name} must lie in [{self._lo:g}, {self._hi:g}] on both axes (radius to "
                f"world_size - radius), got {name}={point!r}"
            )
