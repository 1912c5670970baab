"""The tasks: WaterWorld and the water maze, one engine on pymunk with Gymnasium and torchrl faces.

Map: :mod:`~neorl_torch.envs.config` holds WaterWorld's validated parameters and
:mod:`~neorl_torch.envs.engine` its rules (B worlds in numpy, one pymunk space each);
:mod:`~neorl_torch.envs.waterworld` is the Gymnasium face (single and vector env, registered as
``neorl_torch/WaterWorld-v0`` by ``import neorl_torch``) and :mod:`~neorl_torch.envs.torchrl_env`
the batched torchrl face. :mod:`~neorl_torch.envs.base` says what every batched task env offers a
trainer (:class:`~neorl_torch.envs.base.BatchedTaskEnv`: world state for checkpoints, steps per
second). :mod:`~neorl_torch.envs.watermaze` is a Morris water maze on the same engine, with its
escape-latency metric, and :mod:`~neorl_torch.envs.maze_encoder` the maze's self-supervised
pixel autoencoder. :mod:`~neorl_torch.envs.render` draws frames. Nothing here imports another
layer of the package.
"""

from neorl_torch import DEFAULT_EPISODE_STEPS
from neorl_torch.envs.config import WaterWorldConfig
from neorl_torch.envs.engine import (
    ACTION_DIRECTIONS,
    ACTION_NAMES,
    KIND_GREEN,
    KIND_RED,
    NUM_ACTIONS,
    StepEvents,
    WaterWorldEngine,
)
from neorl_torch.envs.waterworld import WaterWorldEnv, WaterWorldVectorEnv

__all__ = [
    "ACTION_DIRECTIONS",
    "ACTION_NAMES",
    "DEFAULT_EPISODE_STEPS",
    "KIND_GREEN",
    "KIND_RED",
    "NUM_ACTIONS",
    "StepEvents",
    "WaterWorldConfig",
    "WaterWorldEngine",
    "WaterWorldEnv",
    "WaterWorldVectorEnv",
]
