"""The Gymnasium tasks of the state-space studies: envs, dimension names, desired regions.

A task names a Gymnasium env, the names of its observation's dimensions, the two dimensions
neoRL tiles (and, optionally, two more crossed with them as coarse tiles), the goal region that
ends the env's episodes, and a second region for the desire switch. Any other Gymnasium env with
a Box observation and a Discrete action space can be given by id (``--env CartPole-v1``); its
dimensions are then ``dim0 .. dim{d-1}`` and its tiles and region come from the command line.

Acrobot's observation holds the two joint angles as cosines and sines; its goal ("the tip above
the line": ``-cos t1 - cos(t1 + t2) > 1``, Gymnasium's ``_terminal``) is a region of the tip's
height, which the observation does not list. :class:`AcrobotTip` appends the tip's coordinates
(and the angles) so that the goal is a box of two dimensions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class AcrobotTip(gym.ObservationWrapper):
    """Acrobot's observation plus ``theta1, theta2, tip_x, tip_y`` (10 numbers).

    ``tip_x = sin t1 + sin(t1 + t2)`` and ``tip_y = -cos t1 - cos(t1 + t2)`` in link lengths
    (both links are 1 long), y up from the pivot: the episode ends when ``tip_y > 1``.
    """

    NAMES = ("cos1", "sin1", "cos2", "sin2", "omega1", "omega2", "theta1", "theta2", "tip_x",
             "tip_y")

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        base = env.observation_space
        low = np.concatenate([base.low, [-math.pi, -math.pi, -2.0, -2.0]]).astype(np.float32)
        high = np.concatenate([base.high, [math.pi, math.pi, 2.0, 2.0]]).astype(np.float32)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        """Append the angles and the tip's coordinates."""
        c1, s1, c2, s2 = (float(v) for v in observation[:4])
        c12, s12 = c1 * c2 - s1 * s2, s1 * c2 + c1 * s2  # cos, sin of t1 + t2
        extra = [math.atan2(s1, c1), math.atan2(s2, c2), s1 + s12, -c1 - c12]
        return np.concatenate([observation, extra]).astype(np.float32)


@dataclass(frozen=True)
class Task:
    """A Gymnasium task of the state-space studies.

    Attributes:
        env_id: the Gymnasium id.
        names: names of the observation's dimensions (after ``wrapper``).
        dims: the two dimensions neoRL tiles.
        goal: the region that ends an episode (the env's own goal), ``{dim: [lo, hi]}``.
        switch_goal: a second region, desired after the switch.
        velocity_dims: two dimensions crossed with the tiles (None: none).
        velocity_bounds: their bounds ``((lo_u, lo_v), (hi_u, hi_v))``.
        wrapper: an observation wrapper applied after ``gym.make`` (None: none).
        max_episode_steps: the episode limit the studies use (None: the env's own).
    """

    env_id: str
    names: tuple[str, ...]
    dims: tuple[str, str]
    goal: dict = field(default_factory=dict)
    switch_goal: dict = field(default_factory=dict)
    velocity_dims: tuple[str, str] | None = None
    velocity_bounds: tuple | None = None
    wrapper: type | None = None
    max_episode_steps: int | None = None


#: The named tasks. Mountain Car's limit is raised from the env's 200 to 1000 steps so that a
#: learner that has not yet found the flag can (Sutton and Barto's episodes have no limit).
TASKS = {
    "mountain-car": Task(
        env_id="MountainCar-v0", names=("position", "velocity"), dims=("position", "velocity"),
        goal={"position": [0.5, 0.6]}, switch_goal={"position": [-1.2, -1.1]},
        max_episode_steps=1000,
    ),
    "acrobot": Task(
        env_id="Acrobot-v1", names=AcrobotTip.NAMES, dims=("tip_x", "tip_y"),
        goal={"tip_y": [1.0, 2.0]}, switch_goal={"tip_x": [1.0, 2.0], "tip_y": [-1.0, 1.0]},
        velocity_dims=("omega1", "omega2"),
        velocity_bounds=((-4 * math.pi, -9 * math.pi), (4 * math.pi, 9 * math.pi)),
        wrapper=AcrobotTip, max_episode_steps=500,
    ),
}


def task_for(name: str) -> Task:
    """A named task, or one built from any Gymnasium id (dimensions ``dim0 ..``, tiles 0 and 1).

    Raises:
        ValueError: an unknown id, or an env without a Box observation and Discrete actions.
    """
    if name in TASKS:
        return TASKS[name]
    try:
        env = gym.make(name)
    except gym.error.Error as error:
        raise ValueError(
            f"--env {name!r} is neither a named task ({sorted(TASKS)}) nor a Gymnasium id it "
            f"can make ({error})"
        ) from None
    check_spaces(env, name)
    width = env.observation_space.shape[0]
    env.close()
    names = tuple(f"dim{i}" for i in range(width))
    return Task(env_id=name, names=names, dims=(names[0], names[1]))


def check_spaces(env: gym.Env, name: str) -> None:
    """Raise ValueError unless the env has a flat Box observation and a Discrete action space."""
    obs, act = env.observation_space, env.action_space
    if not isinstance(obs, spaces.Box) or len(obs.shape) != 1 or obs.shape[0] < 2:
        raise ValueError(f"env {name!r}: needs a flat Box observation of >= 2 numbers, got {obs}")
    if not isinstance(act, spaces.Discrete):
        raise ValueError(f"env {name!r}: needs a Discrete action space, got {act}")


def make_env(task: Task, max_episode_steps: int | None = None) -> gym.Env:
    """The task's env with its wrapper and episode limit (``max_episode_steps`` overrides)."""
    limit = max_episode_steps or task.max_episode_steps
    env = gym.make(task.env_id, **({"max_episode_steps": limit} if limit else {}))
    if task.wrapper is not None:
        env = task.wrapper(env)
    check_spaces(env, task.env_id)
    return env
