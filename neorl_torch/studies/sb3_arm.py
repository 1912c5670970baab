"""Stable-Baselines3 as an arm kind: any SB3 algorithm, trained by its own loop, scored as neoRL is.

Arm kind ``sb3``, registered as an outside package would register it: an entry point of group
``neorl_torch.arms`` in neorl-torch's ``pyproject.toml``, not a line of
:data:`~neorl_torch.studies.arms.ARM_KINDS` (it proves the protocol of
:mod:`~neorl_torch.studies.arm_api` from inside). Stable-Baselines3 is an optional extra
(``pip install 'neorl-torch[sb3]'``); without it a study with an ``sb3`` arm is refused before
any run starts, with that line.

Every run is one SB3 model in one world, trained by ``model.learn`` for the arm's game minutes,
runs one after another (SB3 trains one model per env); the world of run r, its scoring (the game
reward in 0.2 s bins), progress and logs come from
:class:`~neorl_torch.train.scored_env.ScoredRuns`, so run r meets the world a built-in arm's run r
meets. Run r's model is seeded from
``(seed, r)`` (SB3's ``seed=``, which seeds Python's, numpy's and torch's global generators as
the model is built), so it is the same in any chunk.

Params:

- ``algorithm``: an SB3 algorithm class by name, e.g. ``PPO``, ``A2C``, ``DQN`` (WaterWorld's
  actions are discrete: SB3 refuses SAC, TD3 and DDPG on them, and the check says so);
- ``policy``: the SB3 policy, ``MlpPolicy`` by default;
- ``observation``: ``vector`` (the flat observation normalised as the project's DQN's: positions
  / W, velocities / their maxima, kind +-1) or ``nres`` (the 1508 NRES one-hot features the
  neoRL PC+OVC agent reads, each creep's block signed by its kind; the project's DQN ``nres``);
- ``action_repeat``: game steps each decision is held for (default 5, as the project's DQN: 0.1 s;
  the learner's reward is the sum over the held steps);
- ``algorithm_kwargs``: keyword arguments of the algorithm (``learning_rate``, ``n_steps``,
  ``gamma``, ``policy_kwargs``, ...), checked by building the model once before any run.
  ``policy_kwargs.activation_fn`` (a class in SB3) is written by name, e.g. ``ReLU``: a
  ``torch.nn`` activation (a YAML file cannot hold a class).

The learner gets ``ceil(steps / action_repeat)`` decisions; an algorithm that rounds its budget
up (PPO collects whole rollouts of ``n_steps``) plays on past the arm's minutes, unscored.
"""

from __future__ import annotations

import math
import random
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from neorl_torch.baselines.common import check_choice, check_keys, check_number
from neorl_torch.baselines.dqn_networks import QInput
from neorl_torch.config import ConfigError
from neorl_torch.envs.config import WaterWorldConfig
from neorl_torch.envs.waterworld import WaterWorldEnv
from neorl_torch.studies.arm_api import ARM_API_VERSION, ChunkCost
from neorl_torch.train.chunks import ArmResult, ChunkRequest, check_task
from neorl_torch.train.scored_env import ScoredRuns

#: How to install what the kind needs.
SB3_EXTRA = "pip install 'neorl-torch[sb3]'"
PARAMS = ["algorithm", "policy", "observation", "action_repeat", "algorithm_kwargs"]
DEFAULTS: dict[str, Any] = {"policy": "MlpPolicy", "observation": "vector", "action_repeat": 5,
                            "algorithm_kwargs": {}}
#: CPU s per run and game minute of an sb3 chunk (runs train one after another: no fixed part),
#: fitted to one-thread chunks of 1 and 2 runs x 3 game minutes (``python
#: benchmarks/chunk_costs.py configs/sb3-vs-neorl.yaml --fit 1,2 --minutes 3 --arms "SB3 PPO
#: vector,SB3 DQN vector"``, load average 9-14 on the 2-core machine): PPO 1.41, DQN 2.93; other
#: algorithms are taken at PPO's. The nres input cost PPO about 1.5 times the vector's (2 runs x
#: 1 and 2 game minutes, CPU time).
RUN_MINUTE_SECONDS = {"DQN": 2.93}
DEFAULT_RUN_MINUTE_SECONDS = 1.41
NRES_FACTOR = 1.5
#: Allowed action repeats: divisors of the 10 game steps of a 0.2 s batch (as the DQN's).
ACTION_REPEATS = (1, 2, 5, 10)


def import_sb3(where: str) -> Any:
    """The ``stable_baselines3`` module; a ConfigError naming the extra when it is missing."""
    try:
        import stable_baselines3
    except ImportError:
        raise ConfigError(
            f"{where}: kind 'sb3' needs Stable-Baselines3, an optional extra of neorl-torch: "
            f"{SB3_EXTRA}"
        ) from None
    return stable_baselines3


def algorithm_class(name: Any, where: str) -> Any:
    """The SB3 algorithm class called ``name``; a ConfigError listing the ones there are."""
    sb3 = import_sb3(where)
    from stable_baselines3.common.base_class import BaseAlgorithm

    names = sorted(n for n in dir(sb3) if isinstance(getattr(sb3, n), type)
                   and issubclass(getattr(sb3, n), BaseAlgorithm))
    if not isinstance(name, str) or name not in names:
        raise ConfigError(f"{where}.algorithm must be one of {names} (Stable-Baselines3 "
                          f"{sb3.__version__}), got {name!r}")
    return getattr(sb3, name)


# ---------------------------------------------------------------------------- the learner's env
class HeldAction(gym.Wrapper):
    """Each decision held for ``repeat`` game steps; the reward is their sum."""

    def __init__(self, env: gym.Env, repeat: int) -> None:
        super().__init__(env)
        self.repeat = repeat

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """``repeat`` game steps of ``action``."""
        total = 0.0
        for _ in range(self.repeat):
            obs, reward, terminated, truncated, info = self.env.step(action)
            total += reward
            if terminated or truncated:
                break
        return obs, total, terminated, truncated, info


class LearnerObservation(gym.ObservationWrapper):
    """The flat observation as the learner sees it: ``vector`` [4 + 5C] or ``nres`` [1508]."""

    def __init__(self, env: gym.Env, observation: str, world: WaterWorldConfig) -> None:
        super().__init__(env)
        self.input = QInput(observation, world)
        bound = 1.0 if observation == "nres" else np.inf  # normalised vector: about [-1, 1]
        self.observation_space = gym.spaces.Box(-bound, bound, (self.input.size,), np.float32)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        """[4 + 5C] float32 -> [D] float32."""
        with torch.no_grad():
            return self.input.dense(torch.from_numpy(observation)).numpy()


def learner_env(env: gym.Env, params: dict[str, Any], world: WaterWorldConfig) -> gym.Env:
    """A run's (scored) env as the SB3 learner sees it: held actions, its observation."""
    return LearnerObservation(HeldAction(env, params["action_repeat"]), params["observation"],
                              world)


# ---------------------------------------------------------------------------- the kind
def run_seed(seed: int, run: int) -> int:
    """Run r's seed for SB3 (``seed=``), from (seed, r) only."""
    return int(np.random.SeedSequence(seed, spawn_key=(run,)).generate_state(1, np.uint32)[0])


def algorithm_kwargs(params: dict[str, Any], where: str) -> dict[str, Any]:
    """The algorithm's keyword arguments, ``policy_kwargs.activation_fn`` by name made a class.

    ``{"policy_kwargs": {"activation_fn": "ReLU"}}`` -> ``{"policy_kwargs": {"activation_fn":
    torch.nn.ReLU}}``; a name that is not a ``torch.nn`` module is a ConfigError.
    """
    kwargs = dict(params["algorithm_kwargs"])
    policy_kwargs = kwargs.get("policy_kwargs")
    if isinstance(policy_kwargs, dict) and isinstance(policy_kwargs.get("activation_fn"), str):
        name = policy_kwargs["activation_fn"]
        activation = getattr(torch.nn, name, None)
        if not (isinstance(activation, type) and issubclass(activation, torch.nn.Module)):
            raise ConfigError(
                f"{where}.algorithm_kwargs.policy_kwargs.activation_fn must name a torch.nn "
                f"activation such as ReLU or Tanh, got {name!r}")
        kwargs["policy_kwargs"] = {**policy_kwargs, "activation_fn": activation}
    return kwargs


def make_model(params: dict[str, Any], env: gym.Env, seed: int, where: str) -> Any:
    """The SB3 model of a run, on the CPU; a ConfigError names params SB3 refuses."""
    cls = algorithm_class(params["algorithm"], where)
    kwargs = algorithm_kwargs(params, where)
    try:
        return cls(params["policy"], env, seed=seed, device="cpu", verbose=0, **kwargs)
    except (TypeError, ValueError, AssertionError, KeyError) as error:
        raise ConfigError(
            f"{where}: Stable-Baselines3 refuses {params['algorithm']}({params['policy']!r}, "
            f"**{params['algorithm_kwargs']!r}) on WaterWorld: {type(error).__name__}: "
            f"{str(error).strip().splitlines()[0] if str(error).strip() else ''}"
        ) from None


class SB3Kind:
    """The ``sb3`` arm kind (protocol version 1)."""

    api_version = ARM_API_VERSION

    def validate(self, params: dict[str, Any], where: str, task: str) -> None:
        """Check the params, then build the model once on a WaterWorld (SB3 checks its own)."""
        check_task(task, ("waterworld",), "kind 'sb3'", where)
        check_keys(params, PARAMS, where)
        if "algorithm" not in params:
            raise ConfigError(f"{where}.algorithm is required: an SB3 algorithm by name, e.g. "
                              f"PPO or DQN")
        check_choice(params, "observation", where, ("vector", "nres"))
        if params.get("action_repeat", 5) not in ACTION_REPEATS or \
                isinstance(params.get("action_repeat"), bool):
            raise ConfigError(f"{where}.action_repeat must be one of {list(ACTION_REPEATS)} (a "
                              f"divisor of the 10 game steps of a batch), got "
                              f"{params['action_repeat']!r}")
        check_number(params, "action_repeat", where, 1, integer=True)
        if not isinstance(params.get("algorithm_kwargs", {}), dict):
            raise ConfigError(f"{where}.algorithm_kwargs must be a mapping of the algorithm's "
                              f"keyword arguments, got {params['algorithm_kwargs']!r}")
        if not isinstance(params.get("policy", "MlpPolicy"), str):
            raise ConfigError(f"{where}.policy must be an SB3 policy name such as MlpPolicy, "
                              f"got {params['policy']!r}")
        full = {**DEFAULTS, **params}
        # Building a model seeds Python's, numpy's and torch's global generators: put them back.
        states = (random.getstate(), np.random.get_state(),  # noqa: NPY002 (SB3 seeds it)
                  torch.random.get_rng_state())
        try:
            world = WaterWorldConfig()
            make_model(full, learner_env(WaterWorldEnv(config=world), full, world), 0, where)
        finally:
            random.setstate(states[0])
            np.random.set_state(states[1])  # noqa: NPY002
            torch.random.set_rng_state(states[2])

    def cost(self, params: dict[str, Any]) -> ChunkCost:
        """Runs train one after another: the cost is per run (:data:`RUN_MINUTE_SECONDS`)."""
        full = {**DEFAULTS, **params}
        per_run = RUN_MINUTE_SECONDS.get(full.get("algorithm"), DEFAULT_RUN_MINUTE_SECONDS)
        if full["observation"] == "nres":
            per_run *= NRES_FACTOR
        return ChunkCost(fixed=0.0, per_run=per_run, max_runs=5)

    def run(self, request: ChunkRequest) -> ArmResult:
        """Train one SB3 model per run of the chunk, each in its run's world, seeded (seed, r)."""
        where = f"arm {request.arm!r} params"
        self.validate(request.params, where, request.task)
        params = {**DEFAULTS, **request.params}
        torch.set_num_threads(request.threads)
        scores = ScoredRuns(request, hyperparameters=params)
        decisions = math.ceil(scores.steps_per_run / params["action_repeat"])
        for index, run in enumerate(request.run_ids):
            env = learner_env(scores.env(index), params, request.world)
            model = make_model(params, env, run_seed(request.seed, run), where)
            model.learn(total_timesteps=decisions)
        return scores.result()


#: The kind's object, as its entry point names it.
SB3 = SB3Kind()
