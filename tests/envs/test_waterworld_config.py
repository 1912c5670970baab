"""WaterWorldConfig: derived defaults and errors that name the bad parameter."""

from __future__ import annotations

import math
import re

import pytest

from neorl_torch.envs import WaterWorldConfig

BAD_VALUES = [
    ("world_size", 0.0), ("world_size", -250.0), ("world_size", math.nan), ("world_size", math.inf),
    ("world_size", "250"), ("world_size", True),
    ("steps_per_second", 0), ("steps_per_second", 2.5), ("steps_per_second", True),
    ("num_creeps", 0), ("num_creeps", 3.0),
    ("radius", 0.0), ("radius", -1.0), ("radius", 84.0), ("radius", math.nan),
    ("agent_acceleration", 0.0), ("agent_acceleration", -5.0), ("agent_acceleration", math.inf),
    ("agent_damping", 0.0), ("agent_damping", 1.01),
    ("creep_max_speed", -1.0), ("creep_max_speed", math.nan),
    ("green_probability", 0.0), ("green_probability", 1.5),
    ("green_reward", math.nan), ("red_reward", -math.inf),
]


@pytest.mark.parametrize(("name", "value"), BAD_VALUES,
                         ids=[f"{n}={v!r}" for n, v in BAD_VALUES])
def test_invalid_config_value_raises_naming_the_parameter(name, value):
    with pytest.raises(ValueError, match=re.escape(f"WaterWorldConfig.{name} must be ")) as error:
        WaterWorldConfig(**{name: value})
    assert str(error.value).endswith(f", got {name}={value!r}")


def test_radius_error_states_the_allowed_range():
    message = (
        "WaterWorldConfig.radius must be a number in (0, world_size / 3) = (0, 83.3333), "
        "got radius=84.0"
    )
    with pytest.raises(ValueError, match=re.escape(message)):
        WaterWorldConfig(radius=84.0)


def test_derived_fields_follow_world_size():
    config = WaterWorldConfig(world_size=400.0)
    assert config.radius == round(0.047 * 400.0) == 19.0
    assert config.agent_acceleration == config.creep_max_speed == 100.0
    assert config.dt == 1 / 50
    assert config.observation_size == 4 + 5 * 3


def test_replace_derives_again_unless_given():
    config = WaterWorldConfig().replace(world_size=500.0)
    assert config.radius == 24.0
    assert config.agent_acceleration == config.creep_max_speed == 125.0
    config = WaterWorldConfig().replace(world_size=500.0, radius=10.0)
    assert config.radius == 10.0
    with pytest.raises(ValueError, match=re.escape("got num_creeps=0")):
        WaterWorldConfig().replace(num_creeps=0)


def test_max_agent_speed_bounds_every_reachable_speed():
    # With damping, v <- d (v + a) never exceeds its fixed point a d / (1 - d).
    config = WaterWorldConfig()
    v = 0.0
    for _ in range(10_000):
        v = config.agent_damping * (v + config.agent_acceleration)
    assert v <= config.max_agent_speed
    assert v == pytest.approx(config.max_agent_speed, rel=1e-9)
    # Without damping the bound must still cover a crossing of the whole world from rest.
    undamped = WaterWorldConfig(agent_damping=1.0)
    v, x = 0.0, 0.0
    while x < undamped.world_size:
        v += undamped.agent_acceleration
        x += v * undamped.dt
    assert v < undamped.max_agent_speed
