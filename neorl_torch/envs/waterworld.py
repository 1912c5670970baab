"""Gymnasium faces of WaterWorld: a single env and a batched vector env over one engine."""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from neorl_torch.envs.config import WaterWorldConfig, config_from
from neorl_torch.envs.engine import KIND_GREEN, KIND_RED, NUM_ACTIONS, StepEvents, WaterWorldEngine


def observation_space(config: WaterWorldConfig) -> spaces.Box:
    """The flat observation's ``Box`` for one world (see :class:`WaterWorldEnv`)."""
    r, W, C = config.radius, config.world_size, config.num_creeps
    v_agent, v_creep = config.max_agent_speed, config.creep_max_speed
    low = [r, r, -v_agent, -v_agent] + [r, r, -v_creep, -v_creep, -1.0] * C
    high = [W - r, W - r, v_agent, v_agent] + [W - r, W - r, v_creep, v_creep, 1.0] * C
    return spaces.Box(np.array(low, np.float32), np.array(high, np.float32), dtype=np.float32)


def _make_config(config: WaterWorldConfig | None, params: dict[str, Any]) -> WaterWorldConfig:
    return config_from(WaterWorldConfig, config, params)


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
    random place. When no green creep is left, the board resets. Rules in full: DESIGN.md §2.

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
    | render_mode  | str or None       | None    | ``"rgb_array"`` draws discs with numpy         |
    | world_index  | int               | 0       | id of the world: seeded like world b of a batch |
    | config       | WaterWorldConfig  | None    | all parameters; or pass its fields as keywords |

    ## Vectorized environment
    ``gymnasium.make_vec("neorl_torch/WaterWorld-v0", num_envs=B,
    vectorization_mode="vector_entry_point")`` gives :class:`WaterWorldVectorEnv`, all B worlds
    in one engine.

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

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        render_mode: str | None = None,
        world_index: int = 0,
        config: WaterWorldConfig | None = None,
        **params: Any,
    ) -> None:
        self.config = _make_config(config, params)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got render_mode={render_mode!r}"
            )
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": self.config.steps_per_second}
        self.engine = WaterWorldEngine(self.config, 1, world_ids=[world_index])
        self.action_space = spaces.Discrete(NUM_ACTIONS)
        self.observation_space = observation_space(self.config)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset the world; a given seed reseeds it, otherwise its random stream continues."""
        super().reset(seed=seed)
        if seed is not None:
            self.engine.seed(seed)
        self.engine.reset()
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
        return obs, float(events.reward[0]), False, False, _events_info(events, 0)

    def render(self) -> np.ndarray | None:
        """The current frame as an RGB array (``render_mode="rgb_array"``), else None."""
        if self.render_mode == "rgb_array":
            return self.engine.render(0)
        return None


class WaterWorldVectorEnv(VectorEnv):
    """B independent WaterWorlds in one engine, as a Gymnasium ``VectorEnv``.

    World b is seeded like a single :class:`WaterWorldEnv` with ``world_index=b`` and the same
    seed. Nothing terminates; with ``max_episode_steps`` a world is truncated after that many
    steps and reset in the same call (``AutoresetMode.SAME_STEP``).

    Args:
        num_envs (int): B.
        max_episode_steps (int, optional): truncation horizon in steps; None for no limit.
        render_mode (str, optional): ``"rgb_array"`` renders every world.
        config (WaterWorldConfig, optional): parameters; or pass its fields as keywords.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": ["rgb_array"],
        "render_fps": 50,
        "autoreset_mode": AutoresetMode.SAME_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        config: WaterWorldConfig | None = None,
        **params: Any,
    ) -> None:
        self.config = _make_config(config, params)
        if max_episode_steps is not None and (
            not isinstance(max_episode_steps, int) or max_episode_steps < 1
        ):
            raise ValueError(
                f"max_episode_steps must be None or an integer >= 1, "
                f"got max_episode_steps={max_episode_steps!r}"
            )
        self.engine = WaterWorldEngine(self.config, num_envs)
        self.num_envs = num_envs
        self.render_mode = render_mode
        self.max_episode_steps = max_episode_steps
        self.single_action_space = spaces.Discrete(NUM_ACTIONS)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.single_observation_space = observation_space(self.config)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self._elapsed = np.zeros(num_envs, dtype=np.int64)
        self._every_world = np.ones(num_envs, dtype=bool)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset all worlds; an int seed reseeds the batch (world b like world_index=b)."""
        # Checked before super().reset, which would reject a list of seeds with a vaguer error.
        if seed is not None and not isinstance(seed, (int, np.integer)):
            raise ValueError(
                f"seed must be one int for the whole batch (world b draws from (seed, b)), "
                f"got seed={seed!r}"
            )
        super().reset(seed=seed)
        if seed is not None:
            self.engine.seed(int(seed))
        self.engine.reset()
        self._elapsed[:] = 0
        return self.engine.observation(), {}

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step all worlds; a world that reaches ``max_episode_steps`` is reset at once.

        ``AutoresetMode.SAME_STEP``: a truncated world's returned observation is its first one
        after the reset; ``info["final_obs"]`` holds its last one (masked by ``"_final_obs"``).
        """
        events = self.engine.step(actions)
        self._elapsed += 1
        info = _events_info(events, slice(None))
        # Gymnasium's vector convention: "_key" marks the worlds that carry "key" (here all).
        info.update({f"_{key}": self._every_world for key in list(info)})
        truncated = np.zeros(self.num_envs, dtype=bool)
        if self.max_episode_steps is not None:
            truncated = self._elapsed >= self.max_episode_steps
        if truncated.any():
            info["final_obs"] = self.engine.observation()
            info["_final_obs"] = truncated
            self.engine.reset(truncated)
            self._elapsed[truncated] = 0
        terminated = np.zeros(self.num_envs, dtype=bool)
        return self.engine.observation(), events.reward, terminated, truncated, info

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One RGB frame per world (``render_mode="rgb_array"``), else None."""
        if self.render_mode == "rgb_array":
            return tuple(self.engine.render(b) for b in range(self.num_envs))
        return None
