"""Shared helpers for the WaterWorld tests: quiet scenarios and state snapshots.

A plain module with a unique name (not a conftest), imported by the test files beside it.
"""

from __future__ import annotations

import numpy as np

from neorl_torch.envs import KIND_GREEN, WaterWorldConfig, WaterWorldEngine

# Parking spots for creeps that a test does not use: at rest, green (so the board never resets),
# and far from where the tests move the agent (around the centre and the right-hand walls).
PARKING = ((30.0, 30.0), (30.0, 220.0), (60.0, 220.0))


def park_creeps(engine: WaterWorldEngine, world: int = 0, slots: tuple[int, ...] | None = None
                ) -> None:
    """Put creeps of one world at rest on the parking spots, all green."""
    slots = tuple(range(engine.num_creeps)) if slots is None else slots
    for slot in slots:
        engine.set_creep(world, slot, PARKING[slot % len(PARKING)], speed=0.0, kind=KIND_GREEN)


def quiet_engine(num_worlds: int = 1, seed: int = 0, config: WaterWorldConfig | None = None
                 ) -> WaterWorldEngine:
    """A reset engine whose agents are at the centre at rest and whose creeps are parked."""
    engine = WaterWorldEngine(config, num_worlds, seed=seed)
    engine.reset()
    for b in range(num_worlds):
        park_creeps(engine, b)
    return engine


def snapshot(engine: WaterWorldEngine) -> dict[str, np.ndarray]:
    """Every public piece of the engine's state, copied."""
    return {
        "agent_position": engine.agent_position.copy(),
        "agent_velocity": engine.agent_velocity.copy(),
        "creep_position": engine.creep_position.copy(),
        "creep_velocity": engine.creep_velocity.copy(),
        "creep_kind": engine.creep_kind.copy(),
        "observation": engine.observation(),
    }


def assert_same_state(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
    """Bit-for-bit equality of two snapshots."""
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key, strict=True)
