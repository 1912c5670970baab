"""The compiled physics (the default) against its pymunk reference: the same bits, always."""

from __future__ import annotations

import numpy as np
import pytest

from neorl_torch.envs import KIND_GREEN, KIND_RED, WaterWorldConfig, WaterWorldEngine

EVENT_FIELDS = ("reward", "caught", "contact_position", "contact_kind", "board_reset")
STATE_FIELDS = ("bodies", "creep_direction", "creep_speed", "creep_jitter", "creep_kind")


def _assert_same_step(a, b, ea, eb, where):
    for name in EVENT_FIELDS:
        x, y = getattr(ea, name), getattr(eb, name)
        assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), f"{where}: event {name}"
    sa, sb = a.state_dict(), b.state_dict()
    for name in STATE_FIELDS:
        assert sa[name].tobytes() == sb[name].tobytes(), f"{where}: state {name}"
    assert sa["rng"] == sb["rng"], f"{where}: random streams"


@pytest.mark.parametrize(
    "config",
    [
        WaterWorldConfig(),
        WaterWorldConfig(world_size=100.0, num_creeps=5, green_probability=0.2),
        WaterWorldConfig(agent_damping=1.0, creep_max_speed=400.0, red_reward=-0.5),
    ],
    ids=["default", "small-crowded", "fast-undamped"],
)
def test_compiled_step_equals_pymunk_bit_for_bit(config):
    B, T = 24, 600
    numba_engine = WaterWorldEngine(config, B, seed=5, world_ids=np.arange(B) * 7 + 3,
                                    implementation="compiled")
    pymunk_engine = WaterWorldEngine(
        config, B, seed=5, world_ids=np.arange(B) * 7 + 3, implementation="reference"
    )
    numba_engine.reset()
    pymunk_engine.reset()
    rng = np.random.default_rng(0)
    catches = walls = 0
    for t in range(T):
        # Long pushes one way drive agents into walls and corners; the rest is random play.
        actions = rng.integers(0, 4, B) if t % 40 < 20 else np.full(B, (t // 40) % 4)
        ea, eb = numba_engine.step(actions), pymunk_engine.step(actions)
        _assert_same_step(numba_engine, pymunk_engine, ea, eb, f"step {t}")
        catches += int(ea.caught.sum())
        p = numba_engine.agent_position
        walls += int(((p == config.radius) | (p == config.world_size - config.radius)).sum())
    assert catches > 5 and walls > 100  # catches, respawns and walls were really exercised


def test_compiled_step_equals_pymunk_on_exact_boundaries():
    # Landing exactly on a bound, discs exactly 2 r apart (no catch: the overlap is strict) and
    # a hair closer, a creep exactly on the low bound: the cases where only exact arithmetic
    # agrees.
    config = WaterWorldConfig()
    r, hi = config.radius, config.world_size - config.radius
    step = config.agent_acceleration * config.dt
    engines = [WaterWorldEngine(config, 6, seed=1, implementation=i)
               for i in ("compiled", "reference")]
    for e in engines:
        e.reset()
        e.set_agent(0, (hi - step, 125.0))
        e.set_agent(1, (r + step, 125.0))
        # Action N moves these agents from y = 100 to y = 98.75 (exact in binary).
        e.set_agent(2, (100.0, 100.0))
        e.set_creep(2, 0, (100.0 + 2 * r, 98.75), kind=KIND_GREEN)
        e.set_agent(3, (100.0, 100.0))
        e.set_creep(3, 0, (100.0 + 2 * r - 2.0**-20, 98.75), kind=KIND_RED)
        e.set_creep(4, 1, (r + 0.5, 60.0), direction=(-1.0, 0.0), speed=25.0)
        e.set_creep(5, 2, (hi - 0.25, hi - 0.25), direction=(1.0, 1.0), speed=50.0)
    actions = np.array([2, 3, 0, 0, 1, 1])
    first = None
    for t in range(3):
        events = [e.step(actions) for e in engines]
        _assert_same_step(*engines, *events, f"step {t}")
        first = first or events[0]
    assert not first.caught[2, 0] and first.caught[3, 0]
    assert first.reward[3] == -1.0


def test_physics_must_be_known():
    with pytest.raises(ValueError, match="physics must be one of"):
        WaterWorldEngine(physics="box2d")
