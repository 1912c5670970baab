"""WaterWorld: one engine on pymunk, with Gymnasium and torchrl faces.

Registers ``neorl_torch/WaterWorld-v0`` with Gymnasium on import.
"""

from gymnasium.envs.registration import register, registry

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

#: Default time budget of the registered env: 15 game minutes at 50 steps per second.
DEFAULT_EPISODE_STEPS = 15 * 60 * 50

# ---- WaterWorld (continuing; the time limit is the only end) ----
if "neorl_torch/WaterWorld-v0" not in registry:
    register(
        id="neorl_torch/WaterWorld-v0",
        entry_point="neorl_torch.envs.waterworld:WaterWorldEnv",
        vector_entry_point="neorl_torch.envs.waterworld:WaterWorldVectorEnv",
        max_episode_steps=DEFAULT_EPISODE_STEPS,
    )
