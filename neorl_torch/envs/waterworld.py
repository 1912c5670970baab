"""Gymnasium faces of WaterWorld: a single env and a batched vector env over one engine."""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from neorl_torch.envs import render
from neorl_torch.envs.config import WaterWorldConfig, config_from
from neorl_torch.envs.engine import (
    KIND_GREEN,
    KIND_RED,
    MAX_WORLD_ID,
    NUM_ACTIONS,
    StepEvents,
    WaterWorldEngine,
)


def observation_space(config: WaterWorldConfig) -> spaces.Box:
    """The flat observation's ``Box`` for one world (see :class:`WaterWorldEnv`)."""
    r, W, C = config.radius, config.world_size, config.num_creeps
    v_agent, v_creep = config.max_agent_speed, config.creep_max_speed
    low = [r, r, -v_agent, -v_agent] + [r, r, -v_creep, -v_creep, -1.0] * C
    high = [W - r, W - r, v_agent, v_agent] + [W - r, W - r, v_creep, v_creep, 1.0] * C
    return spaces.Box(np.array(low, np.float32), np.array(high, np.float32), dtype=np.float32)


def _make_config(config: WaterWorldConfig | None, params: dict[str, Any]) -> WaterWorldConfig:
    return config_from(WaterWorldConfig, config, params)


def _check_render_mode(render_mode: object, allowed: list[str]) -> None:
    if render_mode is not None and render_mode not in allowed:
        raise ValueError(
            f"render_mode must be None or one of {allowed}, got render_mode={render_mode!r}"
        )


def _check_seed(seed: object) -> int | None:
    """A reset seed as a Python int (numpy integers too), or None; anything else is refused."""
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(
            f"seed must be None or one non-negative integer (for a vector env: one for the whole "
            f"batch, world b draws from (seed, b)), got seed={seed!r}"
        )
    return int(seed)


def _events_info(events: StepEvents, world: int | slice) -> dict[str, Any]:
    caught = events.caught[world]
    kind = events.contact_kind[world]
    return {
        "caught": caught,
        "contact_position": events.contact_position[world],
        "contact_kind": kind,
        "board_reset": events.board_reset[world],
        "green_caught": (caught & (kind == KIND_GREEN)).sum(axis=-1),
        "red_caught": (caught & (kind == KIND_RED)).sum(axis=-1),
    }


class WaterWorldEnv(gym.Env):
    """Allocentric WaterWorld (after the PyGame Learning Environment), simulated with pymunk.

    ## Description
    The agent (a blue disc) accelerates in four directions inside a closed square. Creeps (green
    or red discs) drift at constant speed and bounce off the walls with a random jitter. Touching
    a creep catches it: +1 for green, -1 for red, and the creep is replaced by a fresh one at a
    random place. When no green creep is left, the board resets. Rules in full: docs/design.md,
    "WaterWorld".

    ## Action Space
    ``Discrete(4)``: 0 = N (-y), 1 = S (+y), 2 = E (+x), 3 = W (-x). Each adds
    ``agent_acceleration`` px/s to the velocity along its direction.

    ## Observation Space
    ``Box(4 + 5 * num_creeps,)`` float32, coordinates local to the world (origin top-left, y down):

    | Num         | Observation                         | Min        | Max            | Unit |
    |-------------|-------------------------------------|------------|----------------|------|
    | 0, 1        | agent x, y                          | r          | W - r          | px   |
    | 2, 3        | agent vx, vy                        | -v_agent   | v_agent        | px/s |
    | 4 + 5i + 0,1| creep i x, y                        | r          | W - r          | px   |
    | 4 + 5i + 2,3| creep i vx, vy                      | -v_creep   | v_creep        | px/s |
    | 4 + 5i + 4  | creep i kind: +1 green, -1 red      | -1         | 1              |      |

    ``v_agent`` is ``config.max_agent_speed`` (a bound never reached), ``v_creep`` is
    ``config.creep_max_speed``.

    ## Rewards
    ``green_reward`` (+1) per green creep caught, ``red_reward`` (-1) per red creep caught.

    ## Starting State
    Agent at the centre at rest; every creep spawned uniformly in ``[1.5 r, W - 1.5 r]^2``.

    ## Episode End
    A continuing task: it never terminates. Runs end by their time budget (truncation by the
    ``TimeLimit`` that ``gymnasium.make`` adds; the registered default is 15 game minutes).

    ## Info
    ``caught`` (bool [C]), ``contact_position`` (float [C, 2], each creep's position at the catch
    test, before respawn: for a caught creep, where it was touched), ``contact_kind`` (int [C]),
    ``board_reset`` (bool), ``green_caught`` and ``red_caught`` (int counts).

    ## Arguments
    | Parameter    | Type              | Default | Description                                    |
    |--------------|-------------------|---------|------------------------------------------------|
    | render_mode  | str or None       | None    | ``"rgb_array"`` frames drawn with numpy;       |
    |              |                   |         | ``"human"`` shows them in a pygame window (the |
    |              |                   |         | ``render`` extra: ``neorl-torch[render]``)     |
    | world_index  | int               | 0       | id of the world: seeded like world b of a batch |
    | config       | WaterWorldConfig  | None    | all parameters; or pass its fields as keywords |

    ## Vectorized environment
    ``gymnasium.make_vec("neorl_torch/WaterWorld-v0", num_envs=B,
    vectorization_mode="vector_entry_point")`` gives :class:`WaterWorldVectorEnv`, all B worlds
    in one engine. The two vectorisations map one ``reset(seed=s)`` to different worlds:

    * ``vector_entry_point``: world b draws from ``(s, b)``, as ``WaterWorldEnv(world_index=b)``
      reset with seed ``s``;
    * ``sync`` / ``async`` (Gymnasium's wrappers of B single envs, each ``world_index=0``): env b
      is reset with seed ``s + b``, so it draws from ``(s + b, 0)``.

    Both are deterministic for a given seed, but they are not the same B worlds.

    ## Version History
    * v0: first version (disc contact; agent bounds [r, W - r] on both axes).

    Examples:
        >>> import gymnasium as gym, neorl_torch.envs
        >>> env = gym.make("neorl_torch/WaterWorld-v0")
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape
        (19,)
        >>> obs, reward, terminated, truncated, info = env.step(2)
        >>> bool(terminated)
        False
    """

    # "human" is offered where pygame is installed (asking for it without pygame still explains
    # what to install), so that Gymnasium's env checker, which tries every mode, passes either way.
    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": [*(["human"] if render.human_available() else []), "rgb_array"],
        "render_fps": 50,
    }

    def __init__(
        self,
        render_mode: str | None = None,
        world_index: int = 0,
        config: WaterWorldConfig | None = None,
        **params: Any,
    ) -> None:
        self.config = _make_config(config, params)
        if render_mode != "human":  # "human" without pygame: HumanWindow says what to install
            _check_render_mode(render_mode, self.metadata["render_modes"])
        if isinstance(world_index, bool) or not isinstance(world_index, (int, np.integer)):
            raise ValueError(
                f"world_index must be an integer in 0..{MAX_WORLD_ID - 1}, "
                f"got world_index={world_index!r}"
            )
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": self.config.steps_per_second}
        self.engine = WaterWorldEngine(self.config, 1, world_ids=[world_index])
        self.action_space = spaces.Discrete(NUM_ACTIONS)
        self.observation_space = observation_space(self.config)
        self._window = render.HumanWindow() if render_mode == "human" else None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset the world; a given seed reseeds it, otherwise its random stream continues."""
        seed = _check_seed(seed)
        super().reset(seed=seed)
        if seed is not None:
            self.engine.seed(seed)
        self.engine.reset()
        if self._window is not None:
            self.render()
        C = self.config.num_creeps
        info = {
            "caught": np.zeros(C, bool),
            "contact_position": self.engine.creep_position[0],
            "contact_kind": self.engine.creep_kind[0],
            "board_reset": False,
            "green_caught": 0,
            "red_caught": 0,
        }
        return self.engine.observation()[0], info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One step of dt game seconds; never terminates (``terminated`` is always False)."""
        a = np.asarray(action)
        if a.shape != ():
            raise ValueError(
                f"action must be one integer in 0..3 (0=N, 1=S, 2=E, 3=W), got shape {a.shape}: "
                f"{action!r}"
            )
        events = self.engine.step(a.reshape(1))
        obs = self.engine.observation()[0]
        if self._window is not None:
            self.render()
        return obs, float(events.reward[0]), False, False, _events_info(events, 0)

    def render(self) -> np.ndarray | None:
        """The current frame as an RGB array (``render_mode="rgb_array"``), else None.

        With ``render_mode="human"`` the frame is shown in a pygame window at ``render_fps``
        (reset and step call this themselves) and None is returned.
        """
        if self.render_mode == "rgb_array":
            return self.engine.render(0)
        if self._window is not None:
            self._window.show(self.engine.render(0), self.metadata["render_fps"])
        return None

    def close(self) -> None:
        """Close the pygame window of ``render_mode="human"``, if any."""
        if self._window is not None:
            self._window.close()
            self._window = None
        super().close()


def make_waterworld(**kwargs: Any) -> WaterWorldEnv:
    """``gymnasium.make``'s entry point of ``neorl_torch/WaterWorld-v0``: a :class:`WaterWorldEnv`.

    Its ``metadata`` always offers ``"human"``: where pygame is missing, Gymnasium would
    otherwise wrap the env in its own HumanRendering, whose error names Gymnasium's extra
    rather than this package's ``render`` extra, which :class:`~.render.HumanWindow` names.
    """
    return WaterWorldEnv(**kwargs)


make_waterworld.metadata = {  # type: ignore[attr-defined]
    **WaterWorldEnv.metadata, "render_modes": ["human", "rgb_array"],
}


class WaterWorldVectorEnv(VectorEnv):
    """B independent WaterWorlds in one engine, as a Gymnasium ``VectorEnv``.

    World b is seeded like a single :class:`WaterWorldEnv` with ``world_index=b`` and the same
    seed. Nothing terminates; with ``max_episode_steps`` a world is truncated after that many
    steps and then reset as ``autoreset_mode`` says (Gymnasium's modes,
    https://farama.org/Vector-Autoreset-Mode):

    * ``NEXT_STEP`` (the default, as Gymnasium's own vector envs): the step that truncates
      returns the world's last observation; the next step resets the world instead of stepping
      it (its action is ignored) and returns the first observation with reward 0 and no flags.
      Gymnasium's vector wrappers (``NormalizeObservation``, ``DtypeObservation``, ...) need it.
    * ``SAME_STEP``: the step that truncates resets the world at once and returns its first
      observation; ``info["final_obs"]`` holds the last one, for the worlds marked in
      ``info["_final_obs"]`` (it is there on every step; unmarked worlds hold the observation of
      the step). torchrl's ``GymWrapper`` takes this mode or ``DISABLED``.
    * ``DISABLED``: nothing is reset by itself; ``reset(options={"reset_mask": mask})`` resets
      the worlds of a bool mask [B]. Stepping a truncated world before that raises.

    A world's random stream does not depend on the mode: a world reset by ``NEXT_STEP`` draws
    its fresh board from where its stream stood when it was truncated, as in the other modes.

    Args:
        num_envs (int): B.
        max_episode_steps (int, optional): truncation horizon in steps; None for no limit.
        render_mode (str, optional): ``"rgb_array"`` renders every world.
        autoreset_mode (AutoresetMode or str, optional): ``NEXT_STEP`` (default), ``SAME_STEP``
            or ``DISABLED``; also the ``autoreset_mode`` attribute and metadata key.
        config (WaterWorldConfig, optional): parameters; or pass its fields as keywords.
        world_ids (sequence of int, optional): the worlds' ids, default ``0..B-1``: world b
            draws from ``(seed, world_ids[b])``, as the torchrl face's (a study's run ids).
    """

    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": ["rgb_array"],
        "render_fps": 50,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        config: WaterWorldConfig | None = None,
        world_ids: Any = None,
        **params: Any,
    ) -> None:
        self.config = _make_config(config, params)
        if max_episode_steps is not None and (
            isinstance(max_episode_steps, bool)
            or not isinstance(max_episode_steps, (int, np.integer))
            or max_episode_steps < 1
        ):
            raise ValueError(
                f"max_episode_steps must be None or an integer >= 1, "
                f"got max_episode_steps={max_episode_steps!r}"
            )
        _check_render_mode(render_mode, self.metadata["render_modes"])
        self.autoreset_mode = _autoreset_mode(autoreset_mode)
        self.metadata = {
            **self.metadata,
            "render_fps": self.config.steps_per_second,
            "autoreset_mode": self.autoreset_mode,
        }
        self.engine = WaterWorldEngine(self.config, num_envs, world_ids=world_ids)
        self.num_envs = num_envs
        self.render_mode = render_mode
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.single_action_space = spaces.Discrete(NUM_ACTIONS)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.single_observation_space = observation_space(self.config)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self._elapsed = np.zeros(num_envs, dtype=np.int64)
        self._every_world = np.ones(num_envs, dtype=bool)
        # Worlds truncated by the last step: reset by the next step (NEXT_STEP) or awaiting a
        # masked reset (DISABLED).
        self._ended = np.zeros(num_envs, dtype=bool)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset all worlds; an int seed reseeds the batch (world b like world_index=b).

        ``options={"reset_mask": mask}`` (bool [B]) resets only the worlds of the mask, without
        a seed.
        """
        # Checked before super().reset, which would reject a list of seeds with a vaguer error.
        if seed is not None and (
            isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0
        ):
            raise ValueError(
                f"seed must be one int for the whole batch (world b draws from (seed, b)), "
                f"a non-negative integer or None, got seed={seed!r}"
            )
        mask = self._reset_mask(options)
        if mask is not None:
            if seed is not None:
                raise ValueError(
                    "reset with options={'reset_mask': ...} takes no seed (a seed reseeds every "
                    f"world of the batch), got seed={seed!r}"
                )
            self.engine.reset(mask)
            self._elapsed[mask] = 0
            self._ended[mask] = False
            return self.engine.observation(), {}
        seed = None if seed is None else int(seed)
        super().reset(seed=seed)
        if seed is not None:
            self.engine.seed(seed)
        self.engine.reset()
        self._elapsed[:] = 0
        self._ended[:] = False
        return self.engine.observation(), {}

    def _reset_mask(self, options: dict[str, Any] | None) -> np.ndarray | None:
        if options is None:
            return None
        if not isinstance(options, dict) or set(options) - {"reset_mask"}:
            raise ValueError(
                f"options must be None or {{'reset_mask': bool array of shape ({self.num_envs},)}}"
                f", got options={options!r}"
            )
        if "reset_mask" not in options:
            return None
        mask = np.asarray(options["reset_mask"])
        if mask.shape != (self.num_envs,) or mask.dtype != bool:
            raise ValueError(
                f"options['reset_mask'] must be a bool array of shape ({self.num_envs},), got "
                f"{options['reset_mask']!r}"
            )
        return mask

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step all worlds; a world that reaches ``max_episode_steps`` is truncated.

        What follows a truncation depends on ``autoreset_mode`` (see the class).
        """
        actions = self.engine.validate_actions(actions)
        ended = self._ended
        if self.autoreset_mode == AutoresetMode.DISABLED and ended.any():
            raise RuntimeError(
                f"worlds {np.flatnonzero(ended).tolist()} were truncated: with "
                f"autoreset_mode=DISABLED reset them with reset(options={{'reset_mask': mask}}) "
                f"before the next step"
            )
        restart = ended.any()  # NEXT_STEP: these worlds are reset in this step, not stepped
        if restart:
            # Their streams are put back after the step, so that the fresh board is drawn from
            # where each stream stood at the truncation.
            streams = self.engine.stream_states(ended)
        events = self.engine.step(actions)
        reward = events.reward
        if restart:
            self.engine.set_stream_states(ended, streams)
            self.engine.reset(ended)
            self._elapsed[ended] = -1  # counted up to 0 below
            reward = np.where(ended, 0.0, reward)
            events = _quiet_events(events, ended, self.engine)
        self._elapsed += 1
        info = _events_info(events, slice(None))
        # Gymnasium's vector convention: "_key" marks the worlds that carry "key" (here all).
        info.update({f"_{key}": self._every_world for key in list(info)})
        truncated = np.zeros(self.num_envs, dtype=bool)
        if self.max_episode_steps is not None:
            truncated = self._elapsed >= self.max_episode_steps
        self._ended = np.zeros(self.num_envs, dtype=bool)
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            # On every step, so that a reader of final_obs (torchrl's GymWrapper) always finds a
            # valid observation; "_final_obs" marks the worlds where it is a final one.
            info["final_obs"] = self.engine.observation()
            info["_final_obs"] = truncated
            if truncated.any():
                self.engine.reset(truncated)
                self._elapsed[truncated] = 0
        elif truncated.any():
            self._ended = truncated.copy()
        terminated = np.zeros(self.num_envs, dtype=bool)
        return self.engine.observation(), reward, terminated, truncated, info

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One RGB frame per world (``render_mode="rgb_array"``), else None."""
        if self.render_mode == "rgb_array":
            return tuple(self.engine.render(b) for b in range(self.num_envs))
        return None


def _autoreset_mode(mode: object) -> AutoresetMode:
    if isinstance(mode, AutoresetMode):
        return mode
    names = [m.value for m in AutoresetMode]
    try:
        return AutoresetMode(mode)
    except ValueError:
        pass
    if isinstance(mode, str) and mode.upper() in AutoresetMode.__members__:
        return AutoresetMode[mode.upper()]
    raise ValueError(
        f"autoreset_mode must be an AutoresetMode or one of {names}, got autoreset_mode={mode!r}"
    )


def _quiet_events(events: StepEvents, worlds: np.ndarray, engine: WaterWorldEngine) -> StepEvents:
    """``events`` with the worlds of mask ``worlds`` as after a reset: nothing happened there."""
    caught = events.caught.copy()
    caught[worlds] = False
    contact_position = events.contact_position.copy()
    contact_position[worlds] = engine.creep_position[worlds]
    contact_kind = events.contact_kind.copy()
    contact_kind[worlds] = engine.creep_kind[worlds]
    board_reset = events.board_reset.copy()
    board_reset[worlds] = False
    return StepEvents(
        reward=np.where(worlds, 0.0, events.reward),
        caught=caught,
        contact_position=contact_position,
        contact_kind=contact_kind,
        board_reset=board_reset,
    )
