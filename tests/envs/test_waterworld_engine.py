"""The WaterWorld rules (docs/design.md, "WaterWorld") as the engine plays them.

Expected values are derived here from the written rules, never copied from a run of the engine.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from waterworld_helpers import PARKING, assert_same_state, quiet_engine, snapshot

from neorl_torch.envs import (
    ACTION_DIRECTIONS,
    KIND_GREEN,
    KIND_RED,
    WaterWorldConfig,
    WaterWorldEngine,
)

CFG = WaterWorldConfig()
W = 250.0  # world side (px), DESIGN default
R = 12.0  # body radius (px) = round(0.047 * 250)
DT = 0.02  # game seconds per step (50 steps/s)
THRUST = 0.25 * W  # velocity added per step by an action (px/s)
DAMPING = 0.975
LO, HI = R, W - R  # bounds of any centre (px)
SPAWN_LO, SPAWN_HI = 1.5 * R, W - 1.5 * R
CENTRE = (W / 2, W / 2)
# Positions computed here and by pymunk (p + v dt in C) may differ by rounding only.
ATOL = 1e-9

# One unit vector per action: 0=N (-y), 1=S (+y), 2=E (+x), 3=W (-x).
DIRECTIONS = {0: (0.0, -1.0), 1: (0.0, 1.0), 2: (1.0, 0.0), 3: (-1.0, 0.0)}


def test_default_config_matches_design_constants():
    assert (CFG.world_size, CFG.radius, CFG.dt, CFG.num_creeps) == (W, R, DT, 3)
    assert CFG.agent_acceleration == THRUST
    assert CFG.creep_max_speed == 0.25 * W
    assert CFG.agent_damping == DAMPING
    assert (CFG.green_reward, CFG.red_reward, CFG.green_probability) == (1.0, -1.0, 0.5)
    np.testing.assert_array_equal(ACTION_DIRECTIONS, [DIRECTIONS[a] for a in range(4)])


# ---------------------------------------------------------------- agent: thrust, damping, walls
@pytest.mark.parametrize("action", [0, 1, 2, 3], ids=["N", "S", "E", "W"])
def test_thrust_adds_quarter_world_per_step_then_damps(action):
    engine = quiet_engine()
    p0, v0 = np.array([120.0, 130.0]), np.array([10.0, -20.0])
    engine.set_agent(0, p0, v0)
    engine.step([action])
    v_thrust = v0 + THRUST * np.array(DIRECTIONS[action])  # added per step, not scaled by dt
    np.testing.assert_allclose(engine.agent_position[0], p0 + v_thrust * DT, rtol=0, atol=ATOL)
    np.testing.assert_allclose(engine.agent_velocity[0], v_thrust * DAMPING, rtol=0, atol=ATOL)


def test_constant_thrust_from_rest_follows_the_recurrence():
    engine = quiet_engine()
    p, v = np.array(CENTRE), np.zeros(2)
    for _ in range(10):  # about 70 px: stays clear of the wall
        engine.step([1])  # S: +y
        v = v + THRUST * np.array([0.0, 1.0])
        p = p + v * DT
        v = v * DAMPING
        np.testing.assert_allclose(engine.agent_position[0], p, rtol=0, atol=ATOL)
        np.testing.assert_allclose(engine.agent_velocity[0], v, rtol=0, atol=ATOL)
    # The recurrence is what DESIGN writes; its closed form pins it (v_n = a d (1 - d^n) / (1 - d)).
    closed = THRUST * DAMPING * (1 - DAMPING**10) / (1 - DAMPING)
    assert engine.agent_velocity[0, 1] == pytest.approx(closed, rel=1e-12)
    assert engine.agent_velocity[0, 0] == 0.0


def test_thrust_scales_with_world_size():
    config = WaterWorldConfig(world_size=500.0)
    engine = quiet_engine(config=config)
    engine.step([2])
    assert config.agent_acceleration == 125.0
    np.testing.assert_allclose(engine.agent_velocity[0], [125.0 * DAMPING, 0.0], atol=ATOL)
    np.testing.assert_allclose(engine.agent_position[0], [250.0 + 125.0 * DT, 250.0], atol=ATOL)


# side: (start position, start velocity, action, clamped axis, bound)
WALL_CASES = {
    "right": ((HI - 1.0, 125.0), (100.0, 30.0), 0, 0, HI),
    "left": ((LO + 1.0, 125.0), (-100.0, 30.0), 0, 0, LO),
    "bottom": ((125.0, HI - 1.0), (30.0, 100.0), 2, 1, HI),
    "top": ((125.0, LO + 1.0), (30.0, -100.0), 2, 1, LO),
}


@pytest.mark.parametrize("side", list(WALL_CASES))
def test_agent_hitting_a_wall_is_clamped_and_stopped_on_that_axis_only(side):
    position, velocity, action, axis, bound = WALL_CASES[side]
    engine = quiet_engine()
    engine.set_agent(0, position, velocity)
    engine.step([action])
    other = 1 - axis
    v_thrust = np.array(velocity) + THRUST * np.array(DIRECTIONS[action])
    assert engine.agent_position[0, axis] == bound
    assert engine.agent_velocity[0, axis] == 0.0
    # The other axis moves freely and is damped as usual.
    assert engine.agent_position[0, other] == pytest.approx(
        position[other] + v_thrust[other] * DT, abs=ATOL
    )
    assert engine.agent_velocity[0, other] == pytest.approx(v_thrust[other] * DAMPING, abs=ATOL)


def test_agent_hitting_a_corner_is_clamped_and_stopped_on_both_axes():
    engine = quiet_engine()
    engine.set_agent(0, (HI - 1.0, HI - 1.0), (100.0, 100.0))
    engine.step([1])
    np.testing.assert_array_equal(engine.agent_position[0], [HI, HI])
    np.testing.assert_array_equal(engine.agent_velocity[0], [0.0, 0.0])


@pytest.mark.parametrize("side", ["high", "low"])
def test_agent_landing_exactly_on_the_bound_is_stopped(side):
    # DESIGN: p' >= W - r and p' <= r clamp, equality included. Regression: pymunk reports a wall
    # only when the discs overlap strictly, so a landing exactly on the bound used to keep (damped)
    # velocity. 236.75 + 62.5 * 0.02 = 238 and 13.25 - 1.25 = 12 are exact in binary.
    if side == "high":
        start, action, bound = HI - THRUST * DT, 2, HI
    else:
        start, action, bound = LO + THRUST * DT, 3, LO
    engine = quiet_engine()
    engine.set_agent(0, (start, 125.0))
    engine.step([action])
    assert engine.agent_position[0, 0] == bound
    assert engine.agent_velocity[0, 0] == 0.0


def test_agent_resting_on_a_wall_can_push_away_from_it():
    engine = quiet_engine()
    engine.set_agent(0, (HI, 125.0))
    engine.step([3])  # W, away from the right wall
    assert engine.agent_position[0, 0] == pytest.approx(HI - THRUST * DT, abs=ATOL)
    assert engine.agent_velocity[0, 0] == pytest.approx(-THRUST * DAMPING, abs=ATOL)


def test_agent_and_creeps_stay_within_bounds_under_random_play():
    engine = WaterWorldEngine(num_worlds=8, seed=3)
    engine.reset()
    rng = np.random.default_rng(3)
    # Pushing one way for a while drives the agents into the walls.
    actions = np.repeat(rng.integers(0, 4, (40, 8)), 25, axis=0)
    hits = 0
    for a in actions:
        engine.step(a)
        assert ((engine.agent_position >= LO) & (engine.agent_position <= HI)).all()
        assert ((engine.creep_position >= LO) & (engine.creep_position <= HI)).all()
        hits += int(((engine.agent_position == LO) | (engine.agent_position == HI)).sum())
    assert hits > 100  # the walls were really met


# ---------------------------------------------------------------- creeps: motion and reflection
def test_creep_moves_straight_at_constant_velocity():
    engine = quiet_engine()
    direction = np.array([3.0, -4.0]) / 5.0
    engine.set_creep(0, 0, (150.0, 80.0), direction=tuple(direction), speed=40.0, kind=KIND_GREEN)
    for n in range(1, 11):
        engine.step([0])
        expected = np.array([150.0, 80.0]) + n * direction * 40.0 * DT
        np.testing.assert_allclose(engine.creep_position[0, 0], expected, rtol=0, atol=ATOL)
        np.testing.assert_allclose(engine.creep_velocity[0, 0], direction * 40.0, atol=ATOL)


# side: (start position, direction, reflected axes, bound per reflected axis)
REFLECT_CASES = {
    "right": ((HI - 0.5, 100.0), (0.6, 0.8), (0,), (HI,)),
    "left": ((LO + 0.5, 100.0), (-0.6, 0.8), (0,), (LO,)),
    "bottom": ((100.0, HI - 0.5), (0.8, 0.6), (1,), (HI,)),
    "top": ((100.0, LO + 0.5), (0.8, -0.6), (1,), (LO,)),
    "corner": ((HI - 0.5, LO + 0.5), (0.6, -0.8), (0, 1), (HI, LO)),
}


@pytest.mark.parametrize("side", list(REFLECT_CASES))
@pytest.mark.parametrize("jitter", [0.0, 0.4, 0.99])
def test_creep_reflects_at_wall_with_jitter_and_keeps_its_speed(side, jitter):
    position, direction, axes, bounds = REFLECT_CASES[side]
    speed = 50.0  # 1 px per step: passes the bound, which is 0.5 px away
    engine = quiet_engine()
    engine.set_creep(0, 0, position, direction=direction, speed=speed, jitter=jitter)
    engine.step([0])
    expected_position = np.array(position) + np.array(direction) * speed * DT
    expected_direction = np.array(direction)
    for axis, bound in zip(axes, bounds, strict=True):
        expected_position[axis] = bound  # placed on the bound
        expected_direction[axis] = -direction[axis] * (1 + 0.5 * jitter)
    expected_direction /= np.linalg.norm(expected_direction)
    np.testing.assert_allclose(engine.creep_position[0, 0], expected_position, rtol=0, atol=ATOL)
    velocity = engine.creep_velocity[0, 0]
    np.testing.assert_allclose(velocity, expected_direction * speed, rtol=0, atol=ATOL)
    assert np.linalg.norm(velocity) == pytest.approx(speed, rel=1e-12)
    # The reflected creep keeps going the new way.
    engine.step([0])
    np.testing.assert_allclose(
        engine.creep_position[0, 0], expected_position + expected_direction * speed * DT,
        rtol=0, atol=ATOL,
    )


def test_creep_landing_exactly_on_the_low_bound_reflects():
    # DESIGN: a creep that would "fall to <= r" is reflected, equality included (regression, as
    # for the agent). 13.25 - 62.5 * 0.02 = 12 exactly.
    engine = quiet_engine()
    engine.set_creep(0, 0, (LO + 1.25, 100.0), direction=(-1.0, 0.0), speed=62.5, jitter=0.5)
    engine.step([0])
    assert engine.creep_position[0, 0, 0] == LO
    np.testing.assert_allclose(engine.creep_velocity[0, 0], [62.5, 0.0], atol=ATOL)


def test_creep_reaching_exactly_the_high_bound_is_not_reflected():
    # DESIGN: the high side reflects a creep that would *pass* W - r (PLE's strict test).
    engine = quiet_engine()
    engine.set_creep(0, 0, (HI - 1.25, 100.0), direction=(1.0, 0.0), speed=62.5)
    engine.step([0])
    assert engine.creep_position[0, 0, 0] == HI
    np.testing.assert_allclose(engine.creep_velocity[0, 0], [62.5, 0.0], atol=ATOL)


def test_creep_speed_never_changes_between_catches():
    engine = WaterWorldEngine(num_worlds=16, seed=11)
    engine.reset()
    rng = np.random.default_rng(11)
    speed = np.linalg.norm(engine.creep_velocity, axis=-1)
    reflections = 0
    for _ in range(1500):
        before = engine.creep_velocity
        events = engine.step(rng.integers(0, 4, 16))
        now = np.linalg.norm(engine.creep_velocity, axis=-1)
        fresh = events.caught | events.board_reset[:, None]  # a new creep in that slot
        np.testing.assert_allclose(now[~fresh], speed[~fresh], rtol=1e-12, atol=1e-12)
        reflections += int((np.sign(engine.creep_velocity) != np.sign(before))[~fresh].sum())
        speed = now
    assert reflections > 50


# ---------------------------------------------------------------- catches and respawns
def _after_east_thrust_from(x: float, y: float) -> np.ndarray:
    """Where an agent at rest at (x, y) is after one E step (the point the catch test uses)."""
    return np.array([x + THRUST * DT, y])


@pytest.mark.parametrize(("kind", "reward"), [(KIND_GREEN, 1.0), (KIND_RED, -1.0)],
                         ids=["green", "red"])
def test_creep_closer_than_2r_to_moved_agent_is_caught_and_respawned(kind, reward):
    engine = quiet_engine()
    engine.set_agent(0, (100.0, 100.0))
    agent_after = _after_east_thrust_from(100.0, 100.0)
    where = agent_after + np.array([0.0, 2 * R - 1e-6])
    engine.set_creep(0, 1, tuple(where), direction=(1.0, 1.0), speed=30.0, kind=kind)
    events = engine.step([2])
    np.testing.assert_array_equal(events.caught, [[False, True, False]])
    assert events.reward[0] == reward
    assert events.contact_kind[0, 1] == kind
    np.testing.assert_allclose(events.contact_position[0, 1], where, rtol=0, atol=ATOL)
    # The slot now holds a fresh spawn that has already made its first move (< 1.25 px), with a
    # diagonal direction; the old creep (moving at 30 px/s along (1, 1)) is gone.
    fresh_position, fresh_velocity = engine.creep_position[0, 1], engine.creep_velocity[0, 1]
    step = 0.25 * W * DT
    assert ((fresh_position >= SPAWN_LO - step) & (fresh_position <= SPAWN_HI + step)).all()
    assert abs(fresh_velocity[0]) == pytest.approx(abs(fresh_velocity[1]), rel=1e-12)
    assert np.linalg.norm(fresh_velocity) < 0.25 * W
    assert not np.allclose(fresh_position, where + np.array([1.0, 1.0]) / math.sqrt(2) * 30 * DT)
    # The other creeps are untouched.
    np.testing.assert_array_equal(engine.creep_position[0, [0, 2]], np.array(PARKING)[[0, 2]])


@pytest.mark.parametrize("angle", [0.0, 0.7, math.pi / 4, 2.0, math.pi, 4.0, 5.5])
def test_creep_just_beyond_2r_is_not_caught(angle):
    engine = quiet_engine()
    engine.set_agent(0, (100.0, 100.0))
    agent_after = _after_east_thrust_from(100.0, 100.0)
    offset = np.array([math.cos(angle), math.sin(angle)])
    engine.set_creep(0, 1, tuple(agent_after + (2 * R + 1e-6) * offset), kind=KIND_RED)
    engine.set_creep(0, 2, tuple(agent_after - (2 * R - 1e-6) * offset), kind=KIND_RED)
    events = engine.step([2])
    np.testing.assert_array_equal(events.caught, [[False, False, True]])
    assert events.reward[0] == -1.0


def test_overlapping_boxes_without_overlapping_discs_is_no_catch():
    # Deviation from PLE on purpose: contact is disc overlap, not bounding-box overlap.
    engine = quiet_engine()
    engine.set_agent(0, (100.0, 100.0))
    agent_after = _after_east_thrust_from(100.0, 100.0)
    engine.set_creep(0, 1, tuple(agent_after + np.array([20.0, 20.0])))  # |d| = 28.3 > 24
    events = engine.step([2])
    assert not events.caught.any()
    assert events.reward[0] == 0.0


def test_catch_test_uses_the_agent_position_after_its_move():
    engine = quiet_engine()
    engine.set_agent(0, (100.0, 100.0))
    # Behind the agent: within 2 r before its move, beyond 2 r after it.
    engine.set_creep(0, 1, (100.0 - 2 * R + 0.5, 100.0), kind=KIND_RED)
    # Ahead: beyond 2 r before the move, within 2 r after it.
    engine.set_creep(0, 2, (100.0 + THRUST * DT + 2 * R - 0.5, 100.0), kind=KIND_GREEN)
    events = engine.step([2])
    np.testing.assert_array_equal(events.caught, [[False, False, True]])
    assert events.reward[0] == 1.0


def test_wall_clamp_happens_before_the_catch_test():
    engine = quiet_engine()
    engine.set_agent(0, (HI - 1.0, 125.0), (500.0, 0.0))  # would overshoot by 10 px, clamped to HI
    engine.set_creep(0, 1, (HI - 2 * R + 0.5, 125.0), kind=KIND_GREEN)  # 23.5 from the bound
    events = engine.step([2])
    assert engine.agent_position[0, 0] == HI
    np.testing.assert_array_equal(events.caught, [[False, True, False]])


def test_creep_moving_into_the_agent_is_caught_only_in_the_next_step():
    # Order in a step: agent moves, catch test, then creeps move.
    engine = quiet_engine()
    engine.set_agent(0, (100.0, 100.0))
    engine.set_creep(0, 1, (100.0, 100.0 + 2 * R + 0.5), direction=(0.0, -1.0), speed=50.0)
    events = engine.step([2])  # creep 24.53 px from the moved agent: no catch; then it moves 1 px
    assert not events.caught.any()
    gap = np.linalg.norm(engine.creep_position[0, 1] - engine.agent_position[0])
    assert gap < 2 * R  # overlapping now, but only the next step's test can catch it
    creep_now = engine.creep_position[0, 1].copy()
    events = engine.step([3])  # W nearly cancels the agent's velocity; it stays in contact
    np.testing.assert_array_equal(events.caught, [[False, True, False]])
    np.testing.assert_allclose(events.contact_position[0, 1], creep_now, rtol=0, atol=ATOL)


def test_caught_creep_is_not_reported_again_in_the_next_step():
    engine = quiet_engine()
    engine.set_agent(0, (100.0, 100.0))
    engine.set_creep(0, 1, (110.0, 100.0), kind=KIND_GREEN)
    first = engine.step([2])
    assert first.caught[0, 1]
    # Put the fresh creep far away: nothing may be caught now (no stale contact).
    engine.set_creep(0, 1, (200.0, 200.0))
    second = engine.step([3])
    assert not second.caught.any()
    assert second.reward[0] == 0.0


def test_several_catches_in_one_step_add_their_rewards():
    engine = quiet_engine()
    engine.set_agent(0, (100.0, 100.0))
    here = _after_east_thrust_from(100.0, 100.0)
    places = here + np.array([[5.0, 0.0], [0.0, 5.0], [-5.0, 0.0]])  # all within 2 r
    for slot, kind in enumerate((KIND_GREEN, KIND_GREEN, KIND_RED)):
        engine.set_creep(0, slot, tuple(places[slot]), kind=kind)
    events = engine.step([2])
    assert events.caught.all()
    assert events.reward[0] == 1.0 + 1.0 - 1.0
    np.testing.assert_array_equal(events.contact_kind, [[KIND_GREEN, KIND_GREEN, KIND_RED]])
    np.testing.assert_allclose(events.contact_position[0], places, rtol=0, atol=ATOL)


def test_rewards_come_from_the_config():
    engine = quiet_engine(config=WaterWorldConfig(green_reward=2.5, red_reward=-4.0))
    engine.set_agent(0, (100.0, 100.0))
    here = _after_east_thrust_from(100.0, 100.0)
    engine.set_creep(0, 1, tuple(here + np.array([5.0, 0.0])), kind=KIND_GREEN)
    engine.set_creep(0, 2, tuple(here - np.array([5.0, 0.0])), kind=KIND_RED)
    events = engine.step([2])
    assert events.reward[0] == 2.5 - 4.0


def test_contact_events_report_every_creep_before_respawn_and_motion():
    engine = quiet_engine()
    engine.set_agent(0, (100.0, 100.0))
    engine.set_creep(0, 0, (180.0, 60.0), direction=(1.0, 0.0), speed=40.0, kind=KIND_RED)
    engine.set_creep(0, 1, (110.0, 100.0), direction=(0.0, 1.0), speed=40.0, kind=KIND_RED)
    engine.set_creep(0, 2, (60.0, 180.0), direction=(0.0, 1.0), speed=40.0, kind=KIND_GREEN)
    before = engine.creep_position[0].copy()
    events = engine.step([2])
    np.testing.assert_array_equal(events.caught, [[False, True, False]])
    np.testing.assert_allclose(events.contact_position[0], before, rtol=0, atol=ATOL)
    np.testing.assert_array_equal(events.contact_kind[0], [KIND_RED, KIND_RED, KIND_GREEN])
    assert not events.board_reset[0]  # a green remains
    # Creeps not caught moved after the test.
    np.testing.assert_allclose(engine.creep_position[0, 0], [180.0 + 0.8, 60.0], atol=ATOL)


def test_spawned_creeps_follow_the_spawn_distribution():
    engine = WaterWorldEngine(num_worlds=1, seed=5)
    kinds, positions, velocities = [], [], []
    for _ in range(3000):
        engine.reset()
        np.testing.assert_array_equal(engine.agent_position[0], CENTRE)
        np.testing.assert_array_equal(engine.agent_velocity[0], [0.0, 0.0])
        kinds.append(engine.creep_kind[0])
        positions.append(engine.creep_position[0])
        velocities.append(engine.creep_velocity[0])
    kinds = np.concatenate(kinds)
    positions, velocities = np.concatenate(positions), np.concatenate(velocities)
    n = kinds.size  # 9000 creeps; bounds below are 4 standard errors
    assert set(np.unique(kinds)) == {KIND_GREEN, KIND_RED}
    assert abs((kinds == KIND_GREEN).mean() - 0.5) < 4 * math.sqrt(0.25 / n)
    # Position uniform in [1.5 r, W - 1.5 r]^2.
    assert (positions >= SPAWN_LO).all() and (positions <= SPAWN_HI).all()
    assert positions.min() < SPAWN_LO + 1.0 and positions.max() > SPAWN_HI - 1.0
    width = SPAWN_HI - SPAWN_LO
    np.testing.assert_allclose(positions.mean(axis=0), W / 2, atol=4 * width / math.sqrt(12 * n))
    # Direction (+-1, +-1)/sqrt(2), each sign equally likely; speed uniform in [0, W/4).
    speed = np.linalg.norm(velocities, axis=-1)
    nonzero = speed > 0
    direction = velocities[nonzero] / speed[nonzero, None]
    np.testing.assert_allclose(np.abs(direction), 1 / math.sqrt(2), rtol=1e-12)
    assert (np.abs((direction > 0).mean(axis=0) - 0.5) < 4 * math.sqrt(0.25 / n)).all()
    vmax = 0.25 * W
    assert (speed < vmax).all() and speed.max() > 0.99 * vmax and speed.min() < 0.01 * vmax
    assert abs(speed.mean() - vmax / 2) < 4 * vmax / math.sqrt(12 * n)


# ---------------------------------------------------------------- board reset
# Far from an agent near (100, 100) or the centre.
PARKING_FAR = ((200.0, 40.0), (40.0, 200.0), (210.0, 210.0))

def test_board_resets_when_no_green_is_left():
    engine = quiet_engine()
    engine.set_agent(0, (180.0, 150.0), (40.0, -30.0))
    for slot in range(3):
        engine.set_creep(0, slot, PARKING_FAR[slot], kind=KIND_RED)
    events = engine.step([0])
    assert events.board_reset[0]
    assert events.reward[0] == 0.0  # no reward for the reset itself
    assert not events.caught.any()
    np.testing.assert_array_equal(engine.agent_position[0], CENTRE)
    np.testing.assert_array_equal(engine.agent_velocity[0], [0.0, 0.0])
    # All creeps were respawned (and have made their first move), none at its old place.
    step = 0.25 * W * DT
    positions = engine.creep_position[0]
    assert ((positions >= SPAWN_LO - step) & (positions <= SPAWN_HI + step)).all()
    assert not np.isclose(positions, np.array(PARKING_FAR)).all(axis=-1).any()
    velocity = engine.creep_velocity[0]
    np.testing.assert_allclose(np.abs(velocity[:, 0]), np.abs(velocity[:, 1]), rtol=1e-12)



def test_catching_the_last_green_resets_the_board_without_extra_reward():
    # Respawns are (almost surely) red with this config, so catching the only green empties the
    # board of greens.
    engine = quiet_engine(config=WaterWorldConfig(green_probability=1e-12))
    engine.set_agent(0, (100.0, 100.0))
    engine.set_creep(0, 0, (110.0, 100.0), kind=KIND_GREEN)
    engine.set_creep(0, 1, PARKING_FAR[1], kind=KIND_RED)
    engine.set_creep(0, 2, PARKING_FAR[2], kind=KIND_RED)
    events = engine.step([2])
    np.testing.assert_array_equal(events.caught, [[True, False, False]])
    assert events.board_reset[0]
    assert events.reward[0] == 1.0
    np.testing.assert_array_equal(engine.agent_position[0], CENTRE)
    np.testing.assert_array_equal(engine.agent_velocity[0], [0.0, 0.0])
    assert not np.isclose(engine.creep_position[0, 1:], np.array(PARKING_FAR[1:])).all()


def test_respawned_green_prevents_the_board_reset():
    # Every spawn is green with this config: catching a red among reds leaves a green.
    engine = quiet_engine(config=WaterWorldConfig(green_probability=1.0))
    engine.set_agent(0, (100.0, 100.0))
    engine.set_creep(0, 0, (110.0, 100.0), kind=KIND_RED)
    engine.set_creep(0, 1, PARKING_FAR[1], kind=KIND_RED)
    engine.set_creep(0, 2, PARKING_FAR[2], kind=KIND_RED)
    events = engine.step([2])
    assert events.caught[0, 0] and not events.board_reset[0]
    assert events.reward[0] == -1.0
    np.testing.assert_array_equal(engine.creep_kind[0], [KIND_GREEN, KIND_RED, KIND_RED])
    assert engine.agent_position[0, 0] == pytest.approx(100.0 + THRUST * DT, abs=ATOL)


def test_board_does_not_reset_while_a_green_remains():
    engine = quiet_engine()
    engine.set_agent(0, (100.0, 100.0))
    engine.set_creep(0, 0, (110.0, 100.0), kind=KIND_GREEN)  # caught
    engine.set_creep(0, 1, PARKING_FAR[1], kind=KIND_GREEN)  # the green that remains
    engine.set_creep(0, 2, PARKING_FAR[2], kind=KIND_RED)
    events = engine.step([2])
    assert events.caught[0, 0] and not events.board_reset[0]
    np.testing.assert_allclose(
        engine.agent_position[0], _after_east_thrust_from(100.0, 100.0), atol=ATOL
    )


# ---------------------------------------------------------------- against a transcription of DESIGN
def _reference_step(agent_p, agent_v, creep_p, creep_dir, creep_speed, creep_jitter, action):
    """docs/design.md's WaterWorld rules, written out directly (no pymunk), for B worlds; no
    respawns."""
    v = agent_v + np.array([DIRECTIONS[int(a)] for a in action]) * THRUST
    q = agent_p + v * DT
    hi, lo = q >= HI, q <= LO
    agent_p = np.where(hi, HI, np.where(lo, LO, q))
    agent_v = np.where(hi | lo, 0.0, v * DAMPING)
    caught = np.linalg.norm(creep_p - agent_p[:, None], axis=-1) < 2 * R
    q = creep_p + creep_dir * creep_speed[..., None] * DT
    hi, lo = q > HI, q <= LO
    creep_p = np.where(hi, HI, np.where(lo, LO, q))
    d = np.where(hi | lo, -creep_dir * (1 + 0.5 * creep_jitter[..., None]), creep_dir)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    return agent_p, agent_v, caught, creep_p, d * creep_speed[..., None]


def _near(rng, anchor, spread, size):
    return np.clip(anchor + rng.uniform(-spread, spread, size), LO, HI)


def test_engine_matches_a_direct_transcription_of_the_rules_on_random_scenarios():
    B, C = 48, 3
    engine = WaterWorldEngine(num_worlds=B, seed=1)
    engine.reset()
    rng = np.random.default_rng(1)
    totals = {"caught": 0, "agent_wall": 0, "creep_wall": 0, "reset": 0}
    for _ in range(25):
        # Scenarios crowded near walls and near the agent, where the rules branch.
        agent_p = np.where(rng.random((B, 1)) < 0.5,
                           _near(rng, rng.choice([LO, HI], (B, 2)), 4.0, (B, 2)),
                           rng.uniform(LO, HI, (B, 2)))
        agent_v = rng.uniform(-150, 150, (B, 2))
        angle = rng.uniform(0, 2 * np.pi, (B, C))
        ring = agent_p[:, None] + rng.uniform(2 * R - 4, 2 * R + 4, (B, C, 1)) * np.stack(
            [np.cos(angle), np.sin(angle)], -1)
        creep_p = np.select(
            [rng.random((B, C, 1)) < 0.4, rng.random((B, C, 1)) < 0.5],
            [np.clip(ring, LO, HI), _near(rng, rng.choice([LO, HI], (B, C, 2)), 1.5, (B, C, 2))],
            rng.uniform(LO, HI, (B, C, 2)),
        )
        angle = rng.uniform(0, 2 * np.pi, (B, C))
        creep_dir = np.stack([np.cos(angle), np.sin(angle)], -1)
        creep_speed = rng.uniform(0, 0.25 * W, (B, C))
        creep_jitter = rng.uniform(0, 1, (B, C))
        kind = rng.integers(0, 2, (B, C))
        action = rng.integers(0, 4, B)
        for b in range(B):
            engine.set_agent(b, tuple(agent_p[b]), tuple(agent_v[b]))
            for c in range(C):
                engine.set_creep(b, c, tuple(creep_p[b, c]), tuple(creep_dir[b, c]),
                                 float(creep_speed[b, c]), int(kind[b, c]),
                                 float(creep_jitter[b, c]))

        events = engine.step(action)
        ref_p, ref_v, ref_caught, ref_creep_p, ref_creep_v = _reference_step(
            agent_p, agent_v, creep_p, creep_dir, creep_speed, creep_jitter, action)

        np.testing.assert_array_equal(events.caught, ref_caught)
        reward = np.where(kind == KIND_GREEN, 1.0, -1.0)
        np.testing.assert_array_equal(events.reward, (reward * ref_caught).sum(axis=1))
        np.testing.assert_allclose(events.contact_position, creep_p, rtol=0, atol=ATOL)
        np.testing.assert_array_equal(events.contact_kind, kind)
        green_left = ((kind == KIND_GREEN) & ~ref_caught).any(axis=1)
        assert not events.board_reset[green_left].any()
        assert events.board_reset[~green_left & ~ref_caught.any(axis=1)].all()
        kept = ~events.board_reset
        np.testing.assert_allclose(engine.agent_position[kept], ref_p[kept], rtol=0, atol=ATOL)
        np.testing.assert_allclose(engine.agent_velocity[kept], ref_v[kept], rtol=0, atol=ATOL)
        assert (engine.agent_position[~kept] == W / 2).all()
        assert (engine.agent_velocity[~kept] == 0.0).all()
        same = kept[:, None] & ~ref_caught
        np.testing.assert_allclose(engine.creep_position[same], ref_creep_p[same], atol=ATOL)
        np.testing.assert_allclose(engine.creep_velocity[same], ref_creep_v[same], atol=ATOL)
        np.testing.assert_array_equal(engine.creep_kind[same], kind[same])

        totals["caught"] += int(ref_caught.sum())
        totals["agent_wall"] += int(((ref_p == LO) | (ref_p == HI)).any(axis=1).sum())
        totals["creep_wall"] += int(((ref_creep_p == LO) | (ref_creep_p == HI)).any(-1).sum())
        totals["reset"] += int(events.board_reset.sum())
    # Every branch of the rules was exercised many times.
    assert min(totals.values()) > 20, totals


# ---------------------------------------------------------------- determinism and independence
def _play(engine: WaterWorldEngine, actions: np.ndarray) -> list[dict[str, np.ndarray]]:
    trajectory = []
    for a in actions:
        events = engine.step(a)
        state = snapshot(engine)
        state.update(reward=events.reward.copy(), caught=events.caught.copy(),
                     contact_position=events.contact_position.copy(),
                     contact_kind=events.contact_kind.copy(), board_reset=events.board_reset.copy())
        trajectory.append(state)
    return trajectory


def _world(trajectory: list[dict[str, np.ndarray]], b: int) -> list[dict[str, np.ndarray]]:
    return [{k: v[b : b + 1] for k, v in state.items()} for state in trajectory]


def test_same_seed_gives_same_rollout():
    actions = np.random.default_rng(0).integers(0, 4, (600, 4))
    runs = []
    for _ in range(2):
        engine = WaterWorldEngine(num_worlds=4, seed=42)
        engine.reset()
        runs.append(_play(engine, actions))
    for a, b in zip(*runs, strict=True):
        assert_same_state(a, b)
    other = WaterWorldEngine(num_worlds=4, seed=43)
    other.reset()
    assert not np.array_equal(runs[0][0]["creep_position"], snapshot(other)["creep_position"])


def test_reseeding_restarts_the_random_stream():
    engine = WaterWorldEngine(num_worlds=2, seed=9)
    engine.reset()
    first = snapshot(engine)
    engine.reset()
    assert not np.array_equal(snapshot(engine)["creep_position"], first["creep_position"])
    engine.seed(9)
    engine.reset()
    assert_same_state(snapshot(engine), first)


def test_world_in_a_batch_equals_a_single_world_with_its_id():
    B, T, seed = 8, 1000, 2
    actions = np.random.default_rng(seed).integers(0, 4, (T, B))
    batch = WaterWorldEngine(num_worlds=B, seed=seed)
    batch.reset()
    together = _play(batch, actions)
    caught = sum(int(s["caught"].sum()) for s in together)
    resets = sum(int(s["board_reset"].sum()) for s in together)
    assert caught > 50 and resets > 0  # events, where worlds could interact, did happen
    for b in range(B):
        single = WaterWorldEngine(num_worlds=1, seed=seed, world_ids=[b])
        single.reset()
        alone = _play(single, actions[:, b : b + 1])
        for step_together, step_alone in zip(_world(together, b), alone, strict=True):
            assert_same_state(step_together, step_alone)


def test_world_ids_choose_the_random_stream_and_layout():
    actions = np.random.default_rng(4).integers(0, 4, (300, 2))
    pair = WaterWorldEngine(num_worlds=2, seed=4, world_ids=[21, 5])
    pair.reset()
    together = _play(pair, actions)
    for b, world_id in enumerate((21, 5)):
        single = WaterWorldEngine(num_worlds=1, seed=4, world_ids=[world_id])
        single.reset()
        alone = _play(single, actions[:, b : b + 1])
        for step_together, step_alone in zip(_world(together, b), alone, strict=True):
            assert_same_state(step_together, step_alone)


def test_actions_of_one_world_do_not_affect_another():
    rng = np.random.default_rng(6)
    actions = rng.integers(0, 4, (800, 3))
    changed = actions.copy()
    changed[:, 0] = rng.integers(0, 4, 800)
    runs = []
    for a in (actions, changed):
        engine = WaterWorldEngine(num_worlds=3, seed=6)
        engine.reset()
        runs.append(_play(engine, a))
    assert not np.array_equal(runs[0][-1]["agent_position"][0], runs[1][-1]["agent_position"][0])
    for b in (1, 2):
        for x, y in zip(_world(runs[0], b), _world(runs[1], b), strict=True):
            assert_same_state(x, y)


def test_partial_reset_touches_only_the_masked_worlds():
    engine = WaterWorldEngine(num_worlds=3, seed=8)
    engine.reset()
    rng = np.random.default_rng(8)
    for _ in range(30):
        engine.step(rng.integers(0, 4, 3))
    before = snapshot(engine)
    engine.reset(np.array([False, True, False]))
    after = snapshot(engine)
    for key in before:
        np.testing.assert_array_equal(after[key][[0, 2]], before[key][[0, 2]], err_msg=key)
    np.testing.assert_array_equal(after["agent_position"][1], CENTRE)
    np.testing.assert_array_equal(after["agent_velocity"][1], [0.0, 0.0])
    assert not np.array_equal(after["creep_position"][1], before["creep_position"][1])
    message = "reset mask must have shape (3,), got shape (2,)"
    with pytest.raises(ValueError, match=re.escape(message)):
        engine.reset(np.array([True, False]))


# ---------------------------------------------------------------- rejected input
OUT_OF_RANGE = "actions must be in 0..3 (0=N, 1=S, 2=E, 3=W), got "
BAD_ACTIONS = {
    "out_of_range_high": ([0, 4], OUT_OF_RANGE + "[4] at worlds [1]"),
    "out_of_range_low": ([-1, 2], OUT_OF_RANGE + "[-1] at worlds [0]"),
    "too_many": ([0, 1, 2], "actions must have shape (2,), one per world, got shape (3,)"),
    "nested": ([[0, 1]], "actions must have shape (2,), one per world, got shape (1, 2)"),
    "scalar": (1, "actions must have shape (2,), one per world, got shape ()"),
    "nan": ([np.nan, 1.0], "actions must be finite, got [nan] at worlds [0]"),
    "non_integer_float": ([1.0, 2.5], "actions must be integers in 0..3, got [2.5] at worlds [1]"),
    "string": (["a", "b"], "actions must be integers in 0..3, got dtype <U1"),
}


@pytest.mark.parametrize("name", list(BAD_ACTIONS))
def test_invalid_action_raises_and_leaves_the_worlds_unchanged(name):
    bad, message = BAD_ACTIONS[name]
    engine, twin = (WaterWorldEngine(num_worlds=2, seed=12) for _ in range(2))
    for e in (engine, twin):
        e.reset()
        e.step([2, 1])
    before = snapshot(engine)
    with pytest.raises(ValueError, match=re.escape(message)):
        engine.step(bad)
    assert_same_state(snapshot(engine), before)
    # Nothing hidden moved either (creep directions, random streams): the worlds go on exactly
    # as a twin that never saw the bad action.
    actions = np.random.default_rng(12).integers(0, 4, (200, 2))
    for a, b in zip(_play(engine, actions), _play(twin, actions), strict=True):
        assert_same_state(a, b)


def test_integral_float_actions_are_accepted():
    engine, twin = (quiet_engine(num_worlds=2) for _ in range(2))
    engine.step(np.array([2.0, 3.0]))
    twin.step(np.array([2, 3]))
    assert_same_state(snapshot(engine), snapshot(twin))


def test_step_before_reset_raises():
    engine = WaterWorldEngine(num_worlds=2, seed=0)
    with pytest.raises(RuntimeError, match=re.escape("call reset() before step()")):
        engine.step([0, 0])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"num_worlds": 0}, "num_worlds must be an integer >= 1, got num_worlds=0"),
        ({"num_worlds": 2.0}, "num_worlds must be an integer >= 1, got num_worlds=2.0"),
        ({"num_worlds": 2, "world_ids": [0]}, "world_ids must be 2 non-negative integers"),
        ({"num_worlds": 2, "world_ids": [0, -1]}, "world_ids must be 2 non-negative integers"),
        ({"seed": -1}, "seed must be a non-negative integer or None, got seed=-1"),
        ({"seed": 1.5}, "seed must be a non-negative integer or None, got seed=1.5"),
    ],
)
def test_invalid_engine_arguments_raise_naming_them(kwargs, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        WaterWorldEngine(**kwargs)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda e: e.set_agent(0, (5.0, 100.0)), "position must lie in [12, 238] on both axes"),
        (lambda e: e.set_agent(0, (np.nan, 100.0)), "position must be two finite numbers (px)"),
        (lambda e: e.set_creep(0, 0, (100.0, 100.0), direction=(0.0, 0.0)),
         "direction must be a non-zero finite vector"),
        (lambda e: e.set_creep(0, 0, (100.0, 100.0), kind=2),
         "kind must be KIND_GREEN (0) or KIND_RED (1)"),
        (lambda e: e.set_creep(0, 0, (100.0, 100.0), jitter=1.0), "jitter must be in [0, 1)"),
        (lambda e: e.set_creep(0, 0, (100.0, 100.0), speed=-1.0), "speed must be >= 0"),
    ],
)
def test_invalid_scenario_setup_raises_and_changes_nothing(call, message):
    engine = quiet_engine()
    before = snapshot(engine)
    with pytest.raises(ValueError, match=re.escape(message)):
        call(engine)
    assert_same_state(snapshot(engine), before)


# ---------------------------------------------------------------- rendering
WHITE, GREEN, RED, AGENT = (255, 255, 255), (40, 140, 40), (150, 95, 95), (60, 60, 140)
WALL = (90, 90, 90)


def test_render_draws_discs_in_design_colours_on_white_inside_the_walls():
    engine = quiet_engine()
    engine.set_agent(0, (150.0, 150.0))
    engine.set_creep(0, 0, (50.0, 60.0), kind=KIND_GREEN)
    engine.set_creep(0, 1, (200.0, 40.0), kind=KIND_RED)
    engine.set_creep(0, 2, (40.0, 200.0), kind=KIND_GREEN)
    image = engine.render(0)
    assert image.dtype == np.uint8 and image.shape == (250, 250, 3)
    # Rows are y, columns x.
    np.testing.assert_array_equal(image[60, 50], GREEN)
    np.testing.assert_array_equal(image[40, 200], RED)
    np.testing.assert_array_equal(image[200, 40], GREEN)
    np.testing.assert_array_equal(image[150, 150], AGENT)
    for row, col in [(0, 0), (249, 249), (0, 249), (249, 0), (0, 125), (125, 249)]:
        np.testing.assert_array_equal(image[row, col], WALL)  # the walls: a band on the edges
    for row, col in [(3, 3), (246, 246), (3, 246), (246, 3), (125, 100), (150, 150 + int(R) + 1)]:
        np.testing.assert_array_equal(image[row, col], WHITE)
    # Each disc has radius r: its area is pi r^2 up to a rim of pixels.
    agent_pixels = int((image == AGENT).all(axis=-1).sum())
    assert abs(agent_pixels - math.pi * R**2) < 2 * math.pi * R
    red_pixels = int((image == RED).all(axis=-1).sum())
    assert red_pixels == pytest.approx(agent_pixels, abs=2 * math.pi * R)
    colours = {tuple(c) for c in image.reshape(-1, 3)}
    assert colours == {WHITE, GREEN, RED, AGENT, WALL}


def test_render_scales_to_the_requested_size():
    engine = quiet_engine()
    engine.set_agent(0, (100.0, 150.0))
    image = engine.render(0, size=500)
    assert image.shape == (500, 500, 3)
    np.testing.assert_array_equal(image[300, 200], AGENT)
    np.testing.assert_array_equal(image[300, 200 + 2 * int(R) + 4], WHITE)


def test_render_shows_the_requested_world():
    engine = quiet_engine(num_worlds=2)
    engine.set_agent(1, (40.0, 60.0))
    np.testing.assert_array_equal(engine.render(1)[60, 40], AGENT)
    np.testing.assert_array_equal(engine.render(0)[60, 40], WHITE)


def test_a_spawn_draws_seven_uniforms_and_places_the_creep_by_the_written_rule():
    # The creep rule on arrays, from the world's own stream: kind, position in the spawn box,
    # diagonal direction, speed, jitter (u[0..6]); the engine's scalar code must give its bits.
    ids = [0, 7, 300, 2**20 - 1]
    engine = WaterWorldEngine(CFG, len(ids), seed=9, world_ids=ids)
    twin = np.random.Generator(np.random.PCG64(np.random.SeedSequence(
        np.random.SeedSequence(9).entropy, spawn_key=(2**20 - 1,))))
    origin = engine._origin[3]
    for c in (0, 2, 1, 0):
        engine._spawn(3, c)
        u = twin.random(7)
        direction = np.where(u[3:5] < 0.5, -1.0, 1.0) / math.sqrt(2.0)
        speed = u[5] * CFG.creep_max_speed
        assert engine._creep_kind[3, c] == (KIND_GREEN if u[0] < CFG.green_probability
                                             else KIND_RED)
        position = origin + (SPAWN_LO + (SPAWN_HI - SPAWN_LO) * u[1:3])
        assert engine._bodies[3, 1 + c, :2].tobytes() == position.tobytes()
        assert engine._bodies[3, 1 + c, 2:].tobytes() == (direction * speed).tobytes()
        assert engine._creep_direction[3, c].tobytes() == direction.tobytes()
        assert engine._creep_speed[3, c] == speed and engine._creep_jitter[3, c] == u[6]
