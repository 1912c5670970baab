"""A Morris water maze on the WaterWorld engine: one hidden, fixed platform to find again and again.

The maze is not a second physics. It is a :class:`~neorl_torch.envs.engine.WaterWorldEngine` with
one creep that never moves and is always green: that creep is the platform. The engine moves the
agent (thrust, damping, wall clamp) and tests disc contact exactly as WaterWorld catches a creep.
After each engine step the maze puts the platform back where it belongs (the engine respawns a
caught creep elsewhere) and restarts every agent that reached it, or that has searched for longer
than the trial timeout, at a random point of the arena's edge, at rest.

Three faces of the same rules live here:

- :class:`WaterMazeConfig`: the parameters, validated;
- :class:`WaterMaze`: B mazes in numpy (state, step, pixels, RGB frames, state dicts);
- :class:`WaterMazeTorchEnv`: the torchrl face, a batched ``EnvBase``;

and one metric, :func:`escape_latencies` (kept over a run by :class:`EscapeLog`).

Coordinates are pixels, origin top-left, x right, y down (as in WaterWorld).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded

from neorl_torch import keys
from neorl_torch.envs import render
from neorl_torch.envs.base import BatchedTaskEnv
from neorl_torch.envs.config import WaterMazeConfig, config_from
from neorl_torch.envs.engine import KIND_GREEN, NUM_ACTIONS, WaterWorldEngine

# The water maze's keys live with the others in neorl_torch.keys; re-exported here.
PIXELS, PLATFORM_POSITION = keys.PIXELS, keys.PLATFORM_POSITION
REACHED, TRIAL_STEPS = keys.REACHED, keys.TRIAL_STEPS

#: The platform is creep slot 0 of the engine.
_PLATFORM_SLOT = 0

#: Distal cues at the walls: (x0, y0, x1, y1) as fractions of world_size, grey level of the pixel
#: observation (background 1, agent 0), RGB colour of :meth:`WaterMaze.render`. Three blocks of
#: different sizes, shades and walls, so that no rotation or mirror maps the image onto itself.
LANDMARKS = (
    ((0.10, 0.00, 0.50, 0.07), 0.30, (200, 70, 60)),  # long dark bar, top wall, left half
    ((0.93, 0.55, 1.00, 0.90), 0.55, (60, 110, 200)),  # medium bar, right wall, lower part
    ((0.00, 0.82, 0.12, 1.00), 0.75, (230, 170, 40)),  # light block, bottom-left corner
)

#: Colour of the platform in :meth:`WaterMaze.render` (for humans; never in the pixels).
PLATFORM_COLOUR = (170, 200, 170)

#: Longest rejection sampling of a start point far enough from the platform, before falling
#: back to the arena corner farthest from it.
_MAX_START_DRAWS = 1000


@dataclass
class MazeEvents:
    """What happened in one step of B mazes.

    Attributes:
        reward (ndarray, [B] float64): reward of the step (``config.reward`` on reaching).
        reached (ndarray, [B] bool): the agent reached the platform.
        timed_out (ndarray, [B] bool): the trial timed out without reaching the platform.
        board_reset (ndarray, [B] bool): the agent was restarted (reached or timed out).
        trial_steps (ndarray, [B] int64): steps of the trial, counting this one; where the agent
            was restarted, the length of the trial that just ended.
        arrival_position (ndarray, [B, 2] float64): where the agent's move ended, before any
            restart (on the platform's edge for a maze that was reached).
        arrival_velocity (ndarray, [B, 2] float64): the agent's velocity there, before any
            restart.
    """

    reward: np.ndarray
    reached: np.ndarray
    timed_out: np.ndarray
    board_reset: np.ndarray
    trial_steps: np.ndarray
    arrival_position: np.ndarray
    arrival_velocity: np.ndarray | None = None


class WaterMaze:
    """B independent water mazes over one WaterWorld engine.

    Args:
        config (WaterMazeConfig, optional): parameters shared by all mazes.
        num_worlds (int): B.
        seed (int, optional): seed of the batch. The engine's streams are WaterWorld's
            (``SeedSequence(seed, spawn_key=(id_b,))``); the start points of maze b come from
            ``SeedSequence(seed, spawn_key=(id_b, 1))``. ``None`` draws fresh entropy.
        world_ids (sequence of int, optional): the id of each maze, default ``0..B-1``. Maze b of
            a batch equals a single maze whose id is ``world_ids[b]``, bit for bit.

    Call :meth:`reset` before the first :meth:`step`.
    """

    def __init__(
        self,
        config: WaterMazeConfig | None = None,
        num_worlds: int = 1,
        seed: int | None = None,
        world_ids: Sequence[int] | np.ndarray | None = None,
    ) -> None:
        self.config = cfg = config if config is not None else WaterMazeConfig()
        self.engine = WaterWorldEngine(cfg.engine_config(), num_worlds, world_ids=world_ids)
        self.num_worlds = B = self.engine.num_worlds
        self.world_ids = self.engine.world_ids
        self.radius = float(cfg.platform_radius)
        self._lo, self._hi = self.radius, cfg.world_size - self.radius  # agent bounds (px)
        self._platform = np.array(cfg.platform_position, dtype=np.float64)  # [2] px
        self._trial_steps = np.zeros(B, dtype=np.int64)
        # Pixel observation: the fixed background (walls' cues), [H, W] float32 in [0, 1].
        self._scale = cfg.image_size / cfg.world_size  # image pixels per world pixel
        self._coords = (np.arange(cfg.image_size) + 0.5) / self._scale  # pixel centres (world px)
        self._background = _draw_landmarks(cfg.image_size, cfg.world_size)
        self.seed(seed)

    # ------------------------------------------------------------------ seeding and reset
    def seed(self, seed: int | None) -> None:
        """Reseed every maze (engine streams and start-point streams)."""
        if seed is not None and (
            not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0
        ):
            raise ValueError(f"seed must be a non-negative integer or None, got seed={seed!r}")
        entropy = np.random.SeedSequence(seed).entropy
        self.engine.seed(entropy)  # SeedSequence(entropy).entropy == entropy
        self._start_rngs = [
            np.random.Generator(
                np.random.PCG64(np.random.SeedSequence(entropy, spawn_key=(int(i), 1)))
            )
            for i in self.world_ids
        ]

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Start mazes afresh: platform in place, agent at rest at a random edge point.

        Args:
            mask (ndarray, [B] bool, optional): mazes to reset; all when ``None``.
        """
        self.engine.reset(mask)  # validates the mask's shape
        worlds = np.arange(self.num_worlds) if mask is None \
            else np.flatnonzero(np.asarray(mask, dtype=bool).reshape(-1))
        for b in worlds:
            self._place_platform(int(b))
            self._restart(int(b))

    def _place_platform(self, b: int) -> None:
        self.engine.set_creep(b, _PLATFORM_SLOT, tuple(self._platform), speed=0.0,
                              kind=KIND_GREEN)

    def _restart(self, b: int) -> None:
        """Put agent b at rest on a random point of the edge, off the platform."""
        self.engine.set_agent(b, tuple(self._draw_start(b)), (0.0, 0.0))
        self._trial_steps[b] = 0

    def _draw_start(self, b: int) -> np.ndarray:
        """A uniform point on the perimeter of the agent's bounds, not touching the platform."""
        lo, hi = self._lo, self._hi
        length = hi - lo
        rng = self._start_rngs[b]
        for _ in range(_MAX_START_DRAWS):
            s = 4.0 * rng.random()
            side = min(int(s), 3)
            t = length * (s - side)
            point = np.array(
                [(lo + t, lo), (hi, lo + t), (hi - t, hi), (lo, hi - t)][side], dtype=np.float64
            )
            if np.hypot(*(point - self._platform)) >= 2.0 * self.radius:
                return point
        corners = np.array([[lo, lo], [hi, lo], [hi, hi], [lo, hi]])
        return corners[np.argmax(np.hypot(*(corners - self._platform).T))]

    # ------------------------------------------------------------------ stepping
    def step(self, actions: np.ndarray) -> MazeEvents:
        """Advance every maze by one step of dt game seconds.

        Args:
            actions (array-like, [B] int): one action per maze, 0=N, 1=S, 2=E, 3=W.

        Returns:
            MazeEvents: the step's reward and events; the state attributes hold the new state
            (restarted agents already on the edge).
        """
        events = self.engine.step(actions)
        # The only creep is always green, so the engine never resets a board itself.
        assert not events.board_reset.any(), "engine reset a water-maze board"
        reached = events.caught[:, _PLATFORM_SLOT].copy()
        # The engine respawned a caught platform elsewhere: put it back.
        moved = (self.engine.creep_position[:, _PLATFORM_SLOT] != self._platform).any(axis=-1)
        for b in np.flatnonzero(moved):
            self._place_platform(int(b))
        self._trial_steps += 1
        trial_steps = self._trial_steps.copy()
        timeout = self.config.timeout_steps
        timed_out = ~reached & (trial_steps >= timeout) if timeout is not None \
            else np.zeros_like(reached)
        board_reset = reached | timed_out
        arrival = self.agent_position
        arrival_velocity = self.agent_velocity
        for b in np.flatnonzero(board_reset):
            self._restart(int(b))
        return MazeEvents(
            reward=events.reward,
            reached=reached,
            timed_out=timed_out,
            board_reset=board_reset,
            trial_steps=trial_steps,
            arrival_position=arrival,
            arrival_velocity=arrival_velocity,
        )

    # ------------------------------------------------------------------ state access
    @property
    def agent_position(self) -> np.ndarray:
        """[B, 2] agent centres (px)."""
        return self.engine.agent_position

    @property
    def agent_velocity(self) -> np.ndarray:
        """[B, 2] agent velocities (px/s)."""
        return self.engine.agent_velocity

    @property
    def platform_position(self) -> np.ndarray:
        """[2] the platform's centre (px)."""
        return self._platform.copy()

    @property
    def trial_steps(self) -> np.ndarray:
        """[B] steps taken in the current trial (0 right after a restart)."""
        return self._trial_steps.copy()

    def pixels(self, positions: np.ndarray | None = None) -> np.ndarray:
        """The pixel observation, float32 [B, 1, H, W] in [0, 1]: cues and agent, no platform.

        Background 1, agent disc 0, antialiased (a pixel's value falls with the share of it the
        disc covers), cue blocks grey. All B images in one vectorised pass.

        Args:
            positions (ndarray, [N, 2], optional): agent centres (px) to draw instead of the
                mazes' agents; gives [N, 1, H, W].
        """
        p = self.agent_position if positions is None else np.asarray(positions, np.float64)
        cover = _disc_coverage(p, self.radius, self._coords, self._scale)  # [N, H, W]
        image = self._background[None] * (1.0 - cover)
        return image[:, None].astype(np.float32)

    def render(self, world: int = 0, size: int | None = None) -> np.ndarray:
        """An RGB frame of one maze for humans, [size, size, 3] uint8, with the platform shown.

        The walls are a grey band along the edges, the cues on them, the discs on top.

        ``size`` defaults to world_size px.
        """
        W = self.config.world_size
        size = math.ceil(W) if size is None else int(size)
        scale = size / W
        coords = (np.arange(size) + 0.5) / scale
        image = np.empty((size, size, 3), dtype=np.float64)
        image[:] = render.BACKGROUND
        for box, _, colour in LANDMARKS:
            cover = _box_coverage(box, size, W)[..., None]
            image = image * (1.0 - cover) + np.asarray(colour, np.float64) * cover
        render.draw_walls(image)
        centres = np.stack([self._platform, self.agent_position[world]])
        covers = _disc_coverage(centres, self.radius, coords, scale)
        for cover, colour in zip(covers, (PLATFORM_COLOUR, render.AGENT), strict=True):
            image = image * (1.0 - cover[..., None]) + np.asarray(colour, np.float64) * cover[
                ..., None]
        return np.round(image).astype(np.uint8)

    def state_dict(self) -> dict:
        """Everything that determines the mazes' future: engine, start streams, trial clocks."""
        return {
            "engine": self.engine.state_dict(),
            "start_rng": [rng.bit_generator.state for rng in self._start_rngs],
            "trial_steps": self._trial_steps.copy(),
            "platform_position": self._platform.copy(),
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`; the maze must have the same config and world ids."""
        if not np.array_equal(state["platform_position"], self._platform):
            raise ValueError(
                f"maze state has its platform at {state['platform_position'].tolist()}, this "
                f"maze at {self._platform.tolist()}"
            )
        self.engine.load_state_dict(state["engine"])
        for rng, rng_state in zip(self._start_rngs, state["start_rng"], strict=True):
            rng.bit_generator.state = rng_state
        self._trial_steps[:] = state["trial_steps"]


def _disc_coverage(centres: np.ndarray, radius: float, coords: np.ndarray, scale: float
                   ) -> np.ndarray:
    """Share of each pixel covered by a disc, [N, H, W] in [0, 1] (antialiased by distance).

    Args:
        centres (ndarray, [N, 2]): disc centres (world px).
        radius (float): disc radius (world px).
        coords (ndarray, [H]): pixel-centre coordinates (world px), the same on both axes.
        scale (float): image pixels per world pixel.
    """
    dx = coords[None, None, :] - centres[:, 0, None, None]  # [N, 1, W]
    dy = coords[None, :, None] - centres[:, 1, None, None]  # [N, H, 1]
    distance = np.sqrt(dx * dx + dy * dy)  # [N, H, W] world px
    # A pixel whose centre is on the rim is half covered; one pixel of ramp around the rim.
    return np.clip((radius - distance) * scale + 0.5, 0.0, 1.0)


def _box_coverage(box: tuple[float, float, float, float], size: int, world_size: float
                  ) -> np.ndarray:
    """Exact share of each pixel covered by a landmark box (fractions of world), [H, W]."""
    edges = np.arange(size + 1) / size  # pixel edges as fractions of the image

    def overlap(a: float, b: float) -> np.ndarray:
        return np.clip(np.minimum(edges[1:], b) - np.maximum(edges[:-1], a), 0.0, None) * size

    x0, y0, x1, y1 = box
    return overlap(y0, y1)[:, None] * overlap(x0, x1)[None, :]


def _draw_landmarks(size: int, world_size: float) -> np.ndarray:
    """The fixed background of the pixel observation, [size, size] float64 in [0, 1]."""
    image = np.ones((size, size))
    for box, grey, _ in LANDMARKS:
        cover = _box_coverage(box, size, world_size)
        image = image * (1.0 - cover) + grey * cover
    return image


def _make_config(config: WaterMazeConfig | None, params: dict[str, Any]) -> WaterMazeConfig:
    return config_from(WaterMazeConfig, config, params)


class WaterMazeTorchEnv(BatchedTaskEnv):
    """B independent water mazes as one torchrl env with ``batch_size=[B]``.

    ## Description
    A Morris water maze in WaterWorld's arena and physics (docs/design.md, "WaterWorld"): a hidden
    platform of radius r sits at a fixed point. Reaching it (disc contact, centres closer than 2 r)
    gives a reward and restarts the agent at rest on a uniformly drawn point of the arena's edge;
    the platform stays where it is, so the agent can learn where it is from the cues on the walls.

    ## Action Space
    ``Categorical(4)`` per maze: 0=N (-y), 1=S (+y), 2=E (+x), 3=W (-x).

    ## Observation Space
    | key               | shape          | dtype   | meaning                                      |
    |-------------------|----------------|---------|----------------------------------------------|
    | pixels            | [B, 1, H, H]   | float32 | arena image in [0, 1]; no platform (below)   |
    | agent_position    | [B, 2]         | float32 | agent centre (px)                            |
    | agent_velocity    | [B, 2]         | float32 | agent velocity (px/s)                        |
    | platform_position | [B, 2]         | float32 | platform centre (px), for analysis only      |
    | reached           | [B]            | bool    | the agent reached the platform in the step   |
    | board_reset       | [B]            | bool    | the agent was restarted (reached/timed out)  |
    | trial_steps       | [B]            | int64   | steps of the trial, counting this step       |
    | reward            | [B, 1]         | float32 | ``config.reward`` on reaching, else 0        |

    ``pixels``: background 1, the agent a black antialiased disc, three grey cue blocks at the
    walls (:data:`LANDMARKS`), so that the image fixes the agent's position and orientation.
    ``trial_steps`` counts the steps since the agent's last (re)start; on a step with
    ``board_reset`` it is the length of the trial that just ended (the escape latency in steps,
    when ``reached``), and the next step reports 1. A reset reports 0.

    ## Rewards
    ``config.reward`` (+1) in the step that reaches the platform.

    ## Starting State
    Each agent at rest on a uniform point of the edge of its bounds ``[r, W - r]^2``, at least
    2 r from the platform's centre.

    ## Episode End
    Continuing task: ``done`` and ``terminated`` are always False. A trial ends (``board_reset``)
    when the platform is reached or after ``trial_timeout_seconds``; nothing should be learned
    across it. Add a ``StepCounter`` transform for a time budget.

    ## Arguments
    | Parameter  | Type                | Default | Description                                |
    |------------|---------------------|---------|--------------------------------------------|
    | num_worlds | int                 | 1       | B                                          |
    | config     | WaterMazeConfig     | None    | parameters, or pass its fields as keywords |
    | seed       | int                 | None    | seed; maze b draws from (seed, id_b)       |
    | world_ids  | sequence of int     | 0..B-1  | ids of the mazes                           |
    | device     | str or torch.device | "cpu"   | device of the outputs (physics on CPU)     |

    ## Version History
    - v0: first version.
    """

    task = "watermaze"

    def __init__(
        self,
        num_worlds: int = 1,
        config: WaterMazeConfig | None = None,
        seed: int | None = None,
        world_ids: Any = None,
        device: str | torch.device = "cpu",
        **params: Any,
    ) -> None:
        self.config = _make_config(config, params)
        self.maze = WaterMaze(self.config, num_worlds, seed=seed, world_ids=world_ids)
        super().__init__(device=device, batch_size=torch.Size([self.maze.num_worlds]))
        self._platform = torch.tensor(self.config.platform_position, dtype=torch.float32)
        self._make_specs()

    def _make_specs(self) -> None:
        cfg, B = self.config, self.maze.num_worlds
        r, W, H = cfg.platform_radius, cfg.world_size, cfg.image_size
        v = cfg.engine_config().max_agent_speed

        def box(lo: float, hi: float, *shape: int) -> Bounded:
            return Bounded(lo, hi, shape=(B, *shape), dtype=torch.float32, device=self.device)

        def flag() -> Categorical:
            return Categorical(2, shape=(B,), dtype=torch.bool, device=self.device)

        self.observation_spec = Composite(
            {
                PIXELS: box(0.0, 1.0, 1, H, H),
                keys.AGENT_POSITION: box(r, W - r, 2),
                keys.AGENT_VELOCITY: box(-v, v, 2),
                PLATFORM_POSITION: box(r, W - r, 2),
                REACHED: flag(),
                keys.BOARD_RESET: flag(),
                TRIAL_STEPS: Unbounded(shape=(B,), dtype=torch.int64, device=self.device),
                # Where each step arrived before a restart, so the move onto the platform can be
                # learned although the agent is restarted in the same step (keys.PRE_RESET).
                keys.PRE_RESET: Composite(
                    {PIXELS: box(0.0, 1.0, 1, H, H), keys.AGENT_POSITION: box(r, W - r, 2),
                     keys.AGENT_VELOCITY: box(-v, v, 2)},
                    shape=(B,),
                    device=self.device,
                ),
            },
            shape=(B,),
            device=self.device,
        )
        self.action_spec = Categorical(NUM_ACTIONS, shape=(B,), dtype=torch.int64,
                                       device=self.device)
        self.reward_spec = Unbounded(shape=(B, 1), dtype=torch.float32, device=self.device)

    def _state(self, events: MazeEvents | None) -> dict[str, torch.Tensor]:
        maze, B = self.maze, self.maze.num_worlds
        if events is None:
            reached = board_reset = torch.zeros(B, dtype=torch.bool)
            trial_steps = torch.from_numpy(maze.trial_steps)
        else:
            reached = torch.from_numpy(events.reached)
            board_reset = torch.from_numpy(events.board_reset)
            trial_steps = torch.from_numpy(events.trial_steps)
        pixels = maze.pixels()
        position = maze.agent_position.astype(np.float32)
        velocity = maze.agent_velocity.astype(np.float32)
        arrival_pixels, arrival, arrival_velocity = pixels, position, velocity
        if events is not None and events.board_reset.any():
            reset = events.board_reset
            arrival = position.copy()
            arrival[reset] = events.arrival_position[reset]
            arrival_velocity = velocity.copy()
            arrival_velocity[reset] = events.arrival_velocity[reset]
            arrival_pixels = pixels.copy()
            arrival_pixels[reset] = maze.pixels(events.arrival_position[reset])
        pre_reset = TensorDict._new_unsafe(
            {
                PIXELS: torch.from_numpy(arrival_pixels),
                keys.AGENT_POSITION: torch.from_numpy(arrival),
                keys.AGENT_VELOCITY: torch.from_numpy(arrival_velocity),
            },
            batch_size=torch.Size([B]),
        )
        state = {
            PIXELS: torch.from_numpy(pixels),
            keys.PRE_RESET: pre_reset,
            keys.AGENT_POSITION: torch.from_numpy(position),
            keys.AGENT_VELOCITY: torch.from_numpy(velocity),
            PLATFORM_POSITION: self._platform.expand(B, 2).clone(),
            REACHED: reached,
            keys.BOARD_RESET: board_reset,
            TRIAL_STEPS: trial_steps,
            keys.DONE: torch.zeros(B, 1, dtype=torch.bool),
            keys.TERMINATED: torch.zeros(B, 1, dtype=torch.bool),
        }
        if self.device.type != "cpu":
            state = {k: t.to(self.device, non_blocking=True) for k, t in state.items()}
        return state

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get(keys.ACTION)
        events = self.maze.step(action.detach().cpu().numpy())
        state = self._state(events)
        state[keys.REWARD] = torch.from_numpy(events.reward.astype(np.float32)).unsqueeze(-1).to(
            self.device)
        return TensorDict._new_unsafe(state, batch_size=self.batch_size, device=self.device)

    def _core(self) -> WaterMaze:
        return self.maze

    def observe_at(self, points: torch.Tensor) -> dict[str, torch.Tensor]:
        """What an agent placed at ``points`` [N, 2] would see: ``{"pixels": [N, 1, H, H]}``.

        For value maps of agents that navigate by the pixels (a latent modality).
        """
        pixels = self.maze.pixels(points.detach().cpu().numpy().astype(np.float64))
        return {PIXELS: torch.from_numpy(pixels)}

    def _reset_state(self) -> dict[str, torch.Tensor]:
        return self._state(None)


def escape_latencies(
    reached: np.ndarray | torch.Tensor,
    trial_steps: np.ndarray | torch.Tensor,
    dt: float,
    board_reset: np.ndarray | torch.Tensor | None = None,
) -> list[np.ndarray]:
    """Escape latency of every trial in a rollout: game seconds from a (re)start to the platform.

    Reads the env's ``("next", "reached")`` and ``("next", "trial_steps")``: in a step that
    reaches the platform, ``trial_steps`` is the trial's length, so latencies are exact even for
    a trial that began before the rollout did.

    Args:
        reached (bool array, [R, T]): the platform was reached, per run and step.
        trial_steps (int array, [R, T]): the env's ``trial_steps`` of the same steps.
        dt (float): game seconds per step.
        board_reset (bool array, [R, T], optional): the env's ``board_reset``. When given, trials
            that timed out (restart without reaching) count too, with their length as latency
            (the censored latency of the Morris convention). Otherwise only found trials count.

    Returns:
        list of R float64 arrays: each run's latencies (s), in the order the trials ended.

    Examples:
        >>> reached = np.array([[False, True, False, False, True]])
        >>> steps = np.array([[7, 8, 1, 2, 3]])
        >>> escape_latencies(reached, steps, dt=0.5)
        [array([4. , 1.5])]
    """
    reached = _as_numpy(reached).astype(bool)
    trial_steps = _as_numpy(trial_steps)
    if reached.ndim != 2 or trial_steps.shape != reached.shape:
        raise ValueError(
            f"reached and trial_steps must both have shape [R, T], got reached "
            f"{tuple(reached.shape)} and trial_steps {tuple(trial_steps.shape)}"
        )
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a finite number > 0 (game seconds per step), got dt={dt!r}")
    ended = reached
    if board_reset is not None:
        board_reset = _as_numpy(board_reset).astype(bool)
        if board_reset.shape != reached.shape:
            raise ValueError(
                f"board_reset must have the shape of reached {tuple(reached.shape)}, got "
                f"{tuple(board_reset.shape)}"
            )
        ended = reached | board_reset
    return [trial_steps[r, ended[r]].astype(np.float64) * dt for r in range(reached.shape[0])]


class EscapeLog:
    """The escape latency of every platform reach of R runs, with the game second it ended.

    Fed batch by batch (:meth:`record`) from the env's ``reached`` and ``trial_steps``, through
    :func:`escape_latencies`; :meth:`late_mean` is what studies report as
    ``escape_latency_s``. ``records`` (one list of (game second, latency s) per run) is plain
    data, for checkpoints.

    Args:
        num_runs (int): R.
        dt (float): game seconds per step.
        records, trials (lists, optional): what to continue from (a checkpoint's).
    """

    def __init__(self, num_runs: int, dt: float,
                 records: list[list[tuple[float, float]]] | None = None,
                 trials: list[list[float]] | None = None) -> None:
        self.dt = dt
        self.records = records if records is not None else [[] for _ in range(num_runs)]
        #: Per run, the latency (s) of every trial in the order they ended, a timed-out trial
        #: counting its length (the Morris convention): the escape-latency-by-trial figure.
        self.trials = trials if trials is not None else [[] for _ in range(num_runs)]

    def record(self, reached: np.ndarray, trial_steps: np.ndarray, start_step: int,
               ended: np.ndarray | None = None) -> None:
        """Append every platform reach of a batch [R, T] that began after ``start_step`` steps.

        ``ended`` ([R, T], the env's ``board_reset``) marks every trial that ended, timed out
        or not; without it only the reaches count as ended trials.
        """
        latencies = escape_latencies(reached, trial_steps, self.dt)
        for r, (steps, found) in enumerate(zip(np.asarray(reached), latencies, strict=True)):
            ends = (start_step + np.flatnonzero(steps) + 1) * self.dt
            self.records[r] += [(float(t), float(latency)) for t, latency in
                                zip(ends, found, strict=True)]
        ended = np.asarray(reached if ended is None else ended, dtype=bool)
        trial_steps = np.asarray(trial_steps)
        for r in range(ended.shape[0]):
            self.trials[r] += [round(float(n) * self.dt, 6) for n in trial_steps[r, ended[r]]]

    def late_mean(self, total_seconds: float, fraction: float = 0.1) -> np.ndarray:
        """Per run: mean escape latency (s) of the trials ending late (NaN if none).

        Late: in the last ``fraction`` of ``total_seconds`` of game time.
        """
        out = np.full(len(self.records), np.nan)
        for r, trials in enumerate(self.records):
            late = [latency for when, latency in trials if when >= (1 - fraction) * total_seconds]
            if late:
                out[r] = float(np.mean(late))
        return out


def _as_numpy(x: np.ndarray | torch.Tensor) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        return x.detach().cpu().numpy()
    return np.asarray(x)
