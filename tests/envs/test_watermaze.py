"""The water maze: specs, reaching and restarting, hidden platform, timeouts, batches, latency."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs, step_mdp

from neorl_torch import keys
from neorl_torch.envs.watermaze import (
    PIXELS,
    PLATFORM_POSITION,
    REACHED,
    TRIAL_STEPS,
    WaterMaze,
    WaterMazeConfig,
    WaterMazeTorchEnv,
    escape_latencies,
)

E = 2  # action east (+x)
OUTPUT_KEYS = (PIXELS, keys.AGENT_POSITION, keys.AGENT_VELOCITY, PLATFORM_POSITION, REACHED,
               keys.BOARD_RESET, TRIAL_STEPS, keys.REWARD)


def on_edge_at_rest(env: WaterMazeTorchEnv, position: torch.Tensor, velocity: torch.Tensor
                    ) -> bool:
    r, W = env.config.platform_radius, env.config.world_size
    on_edge = bool(((position == r) | (position == W - r)).any())
    return on_edge and bool((velocity == 0).all())


@pytest.mark.parametrize("num_worlds", [1, 3])
def test_check_env_specs_passes(num_worlds):
    check_env_specs(WaterMazeTorchEnv(num_worlds, seed=0), seed=0)


def test_reset_puts_agents_on_the_edge_at_rest_and_the_platform_in_place():
    env = WaterMazeTorchEnv(4, seed=1)
    td = env.reset()
    assert td[PIXELS].shape == (4, 1, 32, 32) and td[PIXELS].dtype == torch.float32
    for b in range(4):
        assert on_edge_at_rest(env, td[keys.AGENT_POSITION][b], td[keys.AGENT_VELOCITY][b])
    torch.testing.assert_close(td[PLATFORM_POSITION], torch.tensor([[170.0, 80.0]] * 4))
    np.testing.assert_array_equal(env.maze.engine.creep_position[:, 0], [[170.0, 80.0]] * 4)
    assert td[TRIAL_STEPS].tolist() == [0] * 4
    assert not td[REACHED].any() and not td[keys.BOARD_RESET].any()


def test_reaching_the_platform_rewards_and_restarts_the_agent_on_the_edge_at_rest():
    env = WaterMazeTorchEnv(2, seed=0)
    td = env.reset()
    # World 0 ends 23.75 px (< 2 r = 24) from the platform's centre after one step east.
    env.maze.engine.set_agent(0, (145.0, 80.0))
    env.maze.engine.set_agent(1, (40.0, 200.0))
    td[keys.ACTION] = torch.tensor([E, E])
    out = env.step(td)["next"]
    assert out[keys.REWARD].tolist() == [[1.0], [0.0]]
    assert out[REACHED].tolist() == [True, False]
    assert out[keys.BOARD_RESET].tolist() == [True, False]
    assert out[TRIAL_STEPS].tolist() == [1, 1]  # the trial that ended took one step
    assert on_edge_at_rest(env, out[keys.AGENT_POSITION][0], out[keys.AGENT_VELOCITY][0])
    # The platform stays where it is (the engine's respawn is undone).
    np.testing.assert_array_equal(env.maze.engine.creep_position[:, 0], [[170.0, 80.0]] * 2)


def test_trial_steps_restart_from_one_after_a_restart():
    env = WaterMazeTorchEnv(1, seed=0)
    td = env.reset()
    env.maze.engine.set_agent(0, (145.0, 80.0))
    td[keys.ACTION] = torch.tensor([E])
    td = step_mdp(env.step(td))
    assert td[REACHED].item() and td[TRIAL_STEPS].item() == 1
    td[keys.ACTION] = torch.tensor([E])
    td = step_mdp(env.step(td))
    assert not td[REACHED].item() and td[TRIAL_STEPS].item() == 1


def test_the_platform_is_not_in_the_image():
    a = WaterMaze(WaterMazeConfig(platform_position=(170.0, 80.0)), 1, seed=0)
    b = WaterMaze(WaterMazeConfig(platform_position=(60.0, 190.0)), 1, seed=0)
    for maze in (a, b):
        maze.reset()
        maze.engine.set_agent(0, (120.0, 130.0))
    np.testing.assert_array_equal(a.pixels(), b.pixels())
    a.engine.set_agent(0, (121.5, 130.0))
    assert not np.array_equal(a.pixels(), b.pixels())
    # And the image is not blank: cues and agent are drawn, in [0, 1].
    image = b.pixels()
    assert image.min() == 0.0 and image.max() == 1.0 and (image < 1).mean() > 0.05


def test_the_cues_break_the_arena_symmetry():
    maze = WaterMaze(num_worlds=1, seed=0)
    background = maze.pixels(np.array([[125.0, 125.0]]))[0, 0]
    for transformed in (np.rot90(background, 1), np.rot90(background, 2), np.rot90(background, 3),
                        background[::-1], background[:, ::-1], background.T):
        assert not np.array_equal(transformed, background)


def test_render_shows_the_platform_for_humans():
    env = WaterMazeTorchEnv(1, seed=0)
    env.reset()
    frame = env.render()
    assert frame.shape == (250, 250, 3) and frame.dtype == np.uint8
    assert tuple(frame[80, 170]) == (170, 200, 170)


def test_timeout_restarts_the_agent_without_reward():
    env = WaterMazeTorchEnv(1, seed=0, trial_timeout_seconds=0.1)  # 5 steps
    td = env.reset()
    env.maze.engine.set_agent(0, (60.0, 190.0))
    seen = []
    for _ in range(6):
        td[keys.ACTION] = torch.tensor([E])
        td = env.step(td)
        out = td["next"]
        seen.append((out[TRIAL_STEPS].item(), out[keys.BOARD_RESET].item(), out[REACHED].item(),
                     out[keys.REWARD].item()))
        if out[keys.BOARD_RESET].item():
            assert on_edge_at_rest(env, out[keys.AGENT_POSITION][0], out[keys.AGENT_VELOCITY][0])
        td = step_mdp(td)
    assert seen == [(1, False, False, 0.0), (2, False, False, 0.0), (3, False, False, 0.0),
                    (4, False, False, 0.0), (5, True, False, 0.0), (1, False, False, 0.0)]


def test_no_timeout_when_disabled():
    env = WaterMazeTorchEnv(1, seed=0, trial_timeout_seconds=None)
    env.reset()
    env.maze.engine.set_agent(0, (30.0, 220.0))
    maze = env.maze
    for _ in range(200):
        events = maze.step(np.array([1]))  # south, into the bottom wall, far from the platform
        assert not events.board_reset.any()
    assert events.trial_steps.tolist() == [200]


def test_world_b_of_a_batch_equals_the_single_world_b():
    seed, B, T = 7, 3, 250
    config = WaterMazeConfig(trial_timeout_seconds=1.0)
    batch = WaterMazeTorchEnv(B, config, seed=seed)
    singles = [WaterMazeTorchEnv(1, config, seed=seed, world_ids=[b]) for b in range(B)]
    actions = torch.from_numpy(np.random.default_rng(seed).integers(0, 4, (T, B)))
    td, tds = batch.reset(), [env.reset() for env in singles]
    restarts = 0
    for t in range(T):
        td[keys.ACTION] = actions[t]
        td = step_mdp(batch.step(td), keep_other=False)
        for b, env in enumerate(singles):
            tds[b][keys.ACTION] = actions[t, b : b + 1]
            tds[b] = step_mdp(env.step(tds[b]), keep_other=False)
            for key in OUTPUT_KEYS[:-1]:
                torch.testing.assert_close(td[key][b], tds[b][key][0], rtol=0, atol=0)
        restarts += int(td[keys.BOARD_RESET].sum())
    assert restarts >= B  # timeouts and finds happened, and were the same in both


def test_rollout_never_ends_and_next_is_the_following_root():
    env = WaterMazeTorchEnv(2, seed=3)
    rollout = env.rollout(60, break_when_any_done=False)
    assert rollout.batch_size == torch.Size([2, 60])
    assert not rollout["next", keys.DONE].any() and not rollout["next", keys.TERMINATED].any()
    torch.testing.assert_close(rollout["next", PIXELS][:, :-1], rollout[PIXELS][:, 1:],
                               rtol=0, atol=0)


def run(env: WaterMazeTorchEnv, td, actions: torch.Tensor) -> list:
    outs = []
    for a in actions:
        td[keys.ACTION] = a
        td = env.step(td)
        outs.append(td["next"].select(*OUTPUT_KEYS).clone())
        td = step_mdp(td)
    return outs


def test_world_state_round_trip_resumes_exactly():
    actions = torch.from_numpy(np.random.default_rng(5).integers(0, 4, (120, 2)))
    env = WaterMazeTorchEnv(2, seed=5, trial_timeout_seconds=0.5)
    td = env.reset()
    for a in actions[:40]:
        td[keys.ACTION] = a
        td = step_mdp(env.step(td))
    state = env.world_state()
    first = run(env, td, actions[40:])
    other = WaterMazeTorchEnv(2, seed=99, trial_timeout_seconds=0.5)
    other.load_world_state(state)
    second = run(other, other.reset(), actions[40:])  # the reset hands out the restored mazes
    assert sum(int(o[keys.BOARD_RESET].sum()) for o in first) >= 2
    for a, b in zip(first, second, strict=True):
        for key in OUTPUT_KEYS:
            torch.testing.assert_close(a[key], b[key], rtol=0, atol=0)


def test_reset_with_a_mask_restarts_only_those_worlds():
    env = WaterMazeTorchEnv(3, seed=2)
    td = env.reset()
    for _ in range(10):
        td[keys.ACTION] = torch.tensor([0, 1, 3])
        td = step_mdp(env.step(td))
    before = env.maze.agent_position.copy()
    td.set("_reset", torch.tensor([[False], [True], [False]]))
    out = env.reset(td)
    after = env.maze.agent_position
    np.testing.assert_array_equal(after[[0, 2]], before[[0, 2]])
    assert out[TRIAL_STEPS].tolist() == [10, 0, 10]
    assert on_edge_at_rest(env, out[keys.AGENT_POSITION][1], out[keys.AGENT_VELOCITY][1])


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"world_size": -1.0}, "world_size"),
        ({"steps_per_second": 0}, "steps_per_second"),
        ({"steps_per_second": 50.0}, "steps_per_second"),
        ({"platform_position": (5.0, 80.0)}, "platform_position"),
        ({"platform_position": (170.0, 245.0)}, "platform_position"),
        ({"platform_position": (1.0, 2.0, 3.0)}, "platform_position"),
        ({"platform_position": (float("nan"), 80.0)}, "platform_position"),
        ({"platform_radius": 0.0}, "platform_radius"),
        ({"platform_radius": 60.0}, "platform_radius"),
        ({"image_size": 4}, "image_size"),
        ({"trial_timeout_seconds": 0.0}, "trial_timeout_seconds"),
        ({"agent_acceleration": -1.0}, "agent_acceleration"),
        ({"agent_damping": 1.5}, "agent_damping"),
        ({"reward": float("inf")}, "reward"),
    ],
)
def test_bad_config_raises_naming_the_field(changes, field):
    with pytest.raises(ValueError, match=re.escape(f"WaterMazeConfig.{field} must be")):
        WaterMazeConfig(**changes)


def test_unknown_env_parameter_raises():
    with pytest.raises(ValueError, match=re.escape("unknown WaterMaze parameters ['colour']")):
        WaterMazeTorchEnv(1, colour="red")


def test_escape_latencies_on_a_hand_made_rollout():
    reached = np.array([[False, True, False, False, False, True],
                        [False, False, False, False, False, False]])
    trial_steps = np.array([[9, 10, 1, 2, 3, 4],
                            [1, 2, 3, 4, 5, 6]])
    board_reset = reached | np.array([[False, False, False, False, False, False],
                                      [False, False, True, False, False, False]])
    found = escape_latencies(reached, trial_steps, dt=0.02)
    assert [x.tolist() for x in found] == [[0.2, 0.08], []]
    censored = escape_latencies(torch.from_numpy(reached), torch.from_numpy(trial_steps),
                                dt=0.5, board_reset=board_reset)
    assert [x.tolist() for x in censored] == [[5.0, 2.0], [1.5]]
    with pytest.raises(ValueError, match=re.escape("must both have shape [R, T]")):
        escape_latencies(reached[0], trial_steps[0], dt=0.02)


def test_escape_latencies_match_the_env_in_a_rollout():
    env = WaterMazeTorchEnv(2, seed=0)
    # Actions from a seeded generator: torchrl's default random policy draws from torch's global
    # RNG, whose state depends on which tests ran before.
    generator = torch.Generator().manual_seed(0)

    def policy(td):
        return td.set(keys.ACTION, torch.randint(0, 4, td.batch_size, generator=generator))

    rollout = env.rollout(3000, policy, break_when_any_done=False)
    nxt = rollout["next"]
    latencies = escape_latencies(nxt[REACHED], nxt[TRIAL_STEPS], env.config.dt)
    for b in range(2):
        ends = np.flatnonzero(nxt[REACHED][b].numpy())
        starts = np.concatenate([[-1], ends[:-1]])  # the first trial began at the reset
        np.testing.assert_allclose(latencies[b], (ends - starts) * env.config.dt)
    assert all(len(x) >= 2 for x in latencies)  # several trials per world (6 and 7 here)


def test_render_shows_the_walls_and_the_pixels_do_not_change():
    env = WaterMazeTorchEnv(1, seed=0)
    td = env.reset()
    frame = env.render()
    wall = (90, 90, 90)
    assert tuple(frame[0, 125]) == tuple(frame[249, 125]) == tuple(frame[125, 0]) == wall
    assert tuple(frame[125, 249]) == wall
    # The agent's observation has no walls drawn: its edges are the background or the cues.
    assert (td[PIXELS][0, 0, 16, 0] == 1.0).item()


@pytest.mark.parametrize("world_ids", [[0, 0], [3, 1, 3]])
def test_two_mazes_with_one_id_are_refused(world_ids):
    with pytest.raises(ValueError, match="world_ids must be distinct"):
        WaterMazeTorchEnv(len(world_ids), seed=0, world_ids=world_ids)
