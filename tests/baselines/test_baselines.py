"""Baselines through the arm interface: shapes, independence of runs, hidden reward, checks."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch

from neorl_torch import keys
from neorl_torch.config import ConfigError
from neorl_torch.envs.config import WaterWorldConfig
from neorl_torch.studies.arms import run_chunk, validate_params
from neorl_torch.train.chunks import ChunkRequest
from neorl_torch.train.metrics import reward_rate

#: Small DQN settings so a 0.05-minute chunk (150 steps) already takes gradient steps.
SMALL_DQN = {"hidden": 16, "batch_size": 8, "buffer_size": 500, "learning_starts": 50}


def _request(kind: str, params: dict, runs: int = 2, minutes: float = 0.05, **kw) -> ChunkRequest:
    return ChunkRequest(
        arm=kind, kind=kind, params=params, run_ids=list(range(runs)), seed=3, minutes=minutes, **kw
    )


@pytest.mark.parametrize(
    ("kind", "params"),
    [
        ("dqn", {**SMALL_DQN, "observation": "vector"}),
        ("dqn", {**SMALL_DQN, "observation": "nres"}),
        ("linear-q", {}),
        ("random", {}),
        ("chase", {}),
    ],
    ids=["dqn-vector", "dqn-nres", "linear-q", "random", "chase"],
)
def test_every_baseline_returns_reward_bins_per_run(kind, params):
    progress = []
    result = run_chunk(_request(kind, params, progress=progress.append))
    # 0.05 game minutes = 150 steps = 15 bins of 0.2 s, for each of the 2 runs.
    assert result.rewards.shape == (2, 15)
    assert result.green.shape == result.red.shape == (2, 15)  # one column per 0.2 s batch
    np.testing.assert_array_equal(result.rewards.sum(1), result.green.sum(1) - result.red.sum(1))
    assert result.agent_steps_per_second > 0 and result.wall_seconds > 0
    assert progress and progress[-1] == pytest.approx(0.05)


@pytest.mark.parametrize(
    ("kind", "params"),
    [("random", {}), ("chase", {}), ("linear-q", {}), ("dqn", SMALL_DQN)],
    ids=["random", "chase", "linear-q", "dqn"],
)
def test_a_run_gives_the_same_rewards_in_any_chunk(kind, params):
    # Worlds, initial weights and exploration draw from (seed, run id); replay indices from seed.
    both = run_chunk(_request(kind, params, runs=2, minutes=0.1))
    alone = run_chunk(
        ChunkRequest(arm=kind, kind=kind, params=params, run_ids=[1], seed=3, minutes=0.1)
    )
    assert np.abs(both.rewards[1]).sum() > 0
    np.testing.assert_array_equal(both.rewards[1], alone.rewards[0])


def test_chase_beats_random_over_half_a_minute():
    chase = reward_rate(run_chunk(_request("chase", {}, runs=4, minutes=0.5)).rewards).mean()
    rand = reward_rate(run_chunk(_request("random", {}, runs=4, minutes=0.5)).rewards).mean()
    assert chase > 1.5 > 0.5 > rand


# ---------------------------------------------------------------------------- DQN
def _observations(runs: int, n: int = 5) -> torch.Tensor:
    """Flat observations [n, runs, 19] of real worlds."""
    from neorl_torch.envs.torchrl_env import WaterWorldTorchEnv

    env = WaterWorldTorchEnv(runs, WaterWorldConfig(), seed=0)
    td = env.reset()
    obs = []
    for _ in range(n):
        td.set(keys.ACTION, torch.randint(0, 4, (runs,)))
        td = env.step(td).get(keys.NEXT)
        obs.append(td.get(keys.OBSERVATION))
    return torch.stack(obs)


def test_dqn_observation_modes_have_the_documented_input_widths():
    from neorl_torch.baselines.dqn_networks import QInput

    world = WaterWorldConfig()
    obs = _observations(2)
    vector = QInput("vector", world)
    assert vector.size == 19 and vector.dense(obs).shape == (5, 2, 19)
    assert vector.dense(obs).abs().max() <= 1
    nres = QInput("nres", world)
    dense = nres.dense(obs)
    assert nres.size == 1508 and dense.shape == (5, 2, 1508)
    # 6 active features per stream (one per resolution): the PC block is +1, each OVC block
    # carries its creep's sign (+1 green, -1 red).
    blocks = dense.view(5, 2, 4, 377)
    assert ((blocks != 0).sum(-1) == 6).all()
    np.testing.assert_array_equal(blocks[..., 0, :].sum(-1), 6.0)
    kinds = obs[..., 4:].view(5, 2, 3, 5)[..., 4]
    np.testing.assert_array_equal(blocks[..., 1:, :].sum(-1), 6 * kinds)


def _transitions(key: str, observations: torch.Tensor):
    """Replay-like transitions [n - 1, runs] between consecutive observations [n, runs, ...]."""
    from tensordict import TensorDict

    n, runs = observations.shape[:2]
    return TensorDict(
        {
            key: observations[:-1],
            keys.ACTION: torch.randint(0, 4, (n - 1, runs)),
            keys.NEXT: {
                key: observations[1:],
                keys.REWARD: torch.randn(n - 1, runs, 1),
                keys.DONE: torch.zeros(n - 1, runs, 1, dtype=torch.bool),
                keys.TERMINATED: torch.zeros(n - 1, runs, 1, dtype=torch.bool),
            },
        },
        batch_size=[n - 1, runs],
    )


def _run0_loss_gradients(actor, sample, double_dqn: bool) -> list:
    """Backpropagate run 0's DQN loss on ``sample`` [n, runs]; assert it reaches run 0's
    parameters only, and return the parameters."""
    from torchrl.objectives import DQNLoss, SoftUpdate

    runs = sample.batch_size[1]
    loss = DQNLoss(actor, action_space="categorical", delay_value=True, double_dqn=double_dqn,
                   reduction="none")
    loss.make_value_estimator(gamma=0.99)
    SoftUpdate(loss, tau=0.005)
    out = loss(sample)["loss"]
    assert out.shape == tuple(sample.batch_size)
    out[:, 0].mean().backward()
    params = list(loss.parameters())
    for p in params:
        assert p.shape[0] == runs
        assert p.grad[0].abs().sum() > 0
        assert p.grad[1:].abs().sum() == 0
    return params


@pytest.mark.parametrize("observation", ["vector", "nres"])
def test_dqn_gradient_of_one_runs_loss_touches_only_its_own_network(observation):

    from neorl_torch.baselines.dqn import Args, make_q_network

    runs = 3
    actor = make_q_network(Args(observation=observation, hidden=8), WaterWorldConfig(),
                           list(range(runs)), seed=0)
    obs = _observations(runs, n=6)
    params = _run0_loss_gradients(actor, _transitions(keys.OBSERVATION, obs), double_dqn=False)
    assert params


def test_dqn_networks_of_a_run_do_not_depend_on_the_chunk():
    from neorl_torch.baselines.dqn import Args, make_q_network

    args = Args(observation="vector", hidden=8)
    both = make_q_network(args, WaterWorldConfig(), [0, 1], seed=0)
    alone = make_q_network(args, WaterWorldConfig(), [1], seed=0)
    for a, b in zip(both.parameters(), alone.parameters(), strict=True):
        torch.testing.assert_close(a[1], b[0])


def test_dqn_action_repeat_holds_each_decision_and_discounts_its_reward():
    from tensordict import TensorDict
    from tensordict.nn import TensorDictModule

    from neorl_torch.baselines.dqn import ActionRepeat, decisions

    counter = iter(range(100))
    inner = TensorDictModule(
        lambda obs: torch.full(obs.shape[:1], next(counter)), in_keys=["observation"],
        out_keys=["action"],
    )
    hold = ActionRepeat(inner, repeat=5)
    actions = [hold(TensorDict(observation=torch.zeros(2, 3), batch_size=[2])).get("action")[0]
               for _ in range(10)]
    assert [int(a) for a in actions] == [0] * 5 + [1] * 5

    R, T = 2, 10
    data = TensorDict(
        {
            keys.OBSERVATION: torch.arange(T).expand(R, T).unsqueeze(-1).float(),
            keys.ACTION: torch.zeros(R, T, dtype=torch.long),
            keys.NEXT: {
                keys.OBSERVATION: torch.arange(1, T + 1).expand(R, T).unsqueeze(-1).float(),
                keys.REWARD: torch.zeros(R, T, 1).index_fill_(1, torch.tensor([2, 9]), 1.0),
            },
        },
        batch_size=[R, T],
    )
    out = decisions(data, 5, gamma=0.5)
    assert out.shape == (R, 2)
    np.testing.assert_array_equal(out.get(keys.OBSERVATION)[0, :, 0], [0, 5])
    np.testing.assert_array_equal(out.get((keys.NEXT, keys.OBSERVATION))[0, :, 0], [5, 10])
    np.testing.assert_allclose(out.get((keys.NEXT, keys.REWARD))[0, :, 0], [0.25, 0.0625])


@pytest.mark.parametrize("kind", ["dqn", "linear-q"])
def test_reward_after_minutes_hides_reward_from_the_learner_not_from_the_report(kind, tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    params = {**SMALL_DQN} if kind == "dqn" else {}
    result = run_chunk(
        _request(kind, {**params, "reward_after_minutes": 0.1}, runs=4, minutes=0.2,
                 tb_dir=tmp_path)
    )
    ea = EventAccumulator(str(tmp_path), size_guidance={"scalars": 0})
    ea.Reload()
    game = {e.step: e.value for e in ea.Scalars("charts/proficiency")}
    seen = {e.step: e.value for e in ea.Scalars("charts/learner_reward_per_s")}
    assert sorted(game) == sorted(seen) and len(game) == 60  # one point per 0.2 s batch
    before = [s for s in game if s <= 300]  # 0.1 game minutes = 300 steps
    after = [s for s in game if s > 300]
    assert all(seen[s] == 0 for s in before)
    assert any(game[s] != 0 for s in before)  # the report kept the reward the learner missed
    assert all(seen[s] == pytest.approx(game[s]) for s in after)
    # The reported bins are the game's reward throughout.
    assert np.abs(result.rewards[:, :15]).sum() > 0


# ---------------------------------------------------------------------------- checks
@pytest.mark.parametrize(
    ("kind", "params", "message"),
    [
        ("dqn", {"lr": -1}, "arm DQN.params.lr must be a number > 0, got -1"),
        ("dqn", {"observation": "rgb"},
         "arm DQN.params.observation must be one of ['vector', 'nres', 'pixels'], got 'rgb'"),
        ("dqn", {"conv_channels": 0},
         "arm DQN.params.conv_channels must be an integer in [1, 16384]"),
        ("dqn", {"gamma": 1.0}, "arm DQN.params.gamma must be a number in [0, 1), got 1.0"),
        ("dqn", {"batch_size": 0.5}, "arm DQN.params.batch_size must be an integer >= 1, got 0.5"),
        ("dqn", {"double_dqn": "yes"}, "arm DQN.params.double_dqn must be true or false"),
        ("dqn", {"reward_after_minutes": -2},
         "arm DQN.params.reward_after_minutes must be a number >= 0 or null, got -2"),
        ("dqn", {"learning_rate": 1e-3}, "unknown key arm DQN.params.learning_rate"),
        ("dqn", {"action_repeat": 3},
         "arm DQN.params.action_repeat must be one of [1, 2, 5, 10] (a divisor of the 10 game "
         "steps of a batch), got 3"),
        ("linear-q", {"alpha": 0}, "arm DQN.params.alpha must be a number in (0, 1], got 0"),
        ("linear-q", {"epsilon": 2}, "arm DQN.params.epsilon must be a number in [0, 1], got 2"),
        ("linear-q", {"share_ovc": 1}, "arm DQN.params.share_ovc must be true or false, got 1"),
        ("chase", {"speed": 0}, "arm DQN.params.speed must be a number > 0, got 0"),
        ("chase", {"avoid": -1}, "arm DQN.params.avoid must be a number >= 0, got -1"),
        ("random", {"speed": 1}, "unknown key arm DQN.params.speed; allowed: []"),
    ],
)
def test_validate_rejects_bad_params_naming_the_key(kind, params, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        validate_params(kind, params, "arm DQN.params")


def test_validate_accepts_the_defaults():
    from neorl_torch.baselines import dqn, linear_q, scripted

    for kind, module in [("dqn", dqn), ("linear-q", linear_q), ("chase", scripted)]:
        fields = module.PARAMS if hasattr(module, "PARAMS") else module.CHASE_PARAMS
        validate_params(kind, {k: getattr(module.Args(), k) for k in fields}, "arm")
    validate_params("random", {}, "arm")


@pytest.mark.parametrize(
    ("kind", "params", "message"),
    [
        # an integer choice is not met by a bool (True == 1) or a float (5.0 == 5)
        ("dqn", {"action_repeat": True}, "arm A.action_repeat must be one of [1, 2, 5, 10] (a "
         "divisor of the 10 game steps of a batch), got True"),
        ("ppo", {"action_repeat": 5.0}, "arm A.action_repeat must be one of [1, 2, 5, 10]"),
        ("dqn", {"hidden": True}, "arm A.hidden must be an integer in [1, 16384], got True"),
        ("dqn", {"first_layer": 1}, "arm A.first_layer must be one of ['exact', 'lazy'], got 1"),
        ("dqn", {"runs": 4}, "unknown key arm A.runs"),  # a common argument is not a param
        ("chase", {"lead": float("nan")}, "arm A.lead must be a number >= 0, got nan"),
    ],
)
def test_each_field_is_checked_against_its_declaration(kind, params, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        validate_params(kind, params, "arm A")


def test_a_validated_params_mapping_is_the_typed_args_with_the_values_as_given():
    from neorl_torch.baselines import dqn, linear_q, ppo, scripted

    args = dqn.validate_dqn({"observation": "nres", "lr": 1, "n_step": 3}, "arm A")
    assert isinstance(args, dqn.Args)
    assert (args.observation, args.lr, args.n_step, args.hidden) == ("nres", 1, 3, 128)
    assert isinstance(ppo.validate_ppo({"epochs": 2}, "arm A"), ppo.Args)
    assert linear_q.validate_linear_q({"alpha": 0.2}, "arm A").alpha == 0.2
    assert scripted.validate_chase({}, "arm A").speed == 600.0


def test_the_common_arguments_are_written_once_and_every_script_takes_them():
    import dataclasses

    from neorl_torch.baselines import common, dqn, linear_q, ppo, scripted

    names = [f.name for f in dataclasses.fields(common.CommonArgs)]
    assert names == ["runs", "minutes", "seed", "threads", "tb_dir", "task"]
    for module in (dqn, ppo, linear_q, scripted):
        assert issubclass(module.Args, common.CommonArgs)
        fields = [f.name for f in dataclasses.fields(module.Args)]
        assert fields[:len(names)] == names
        assert not set(names) & set(common.algorithm_fields(module.Args))
    assert scripted.Args().minutes == 3.0 and dqn.Args().minutes == 15.0  # an arm's own default
    args = common.parse_args(linear_q.Args, ["--runs", "3", "--task", "waterworld",
                                             "--alpha", "0.2"])
    assert (args.runs, args.task, args.alpha) == (3, "waterworld", 0.2)


@pytest.mark.parametrize("module", ["dqn", "linear_q", "scripted"])
def test_each_baseline_runs_as_a_script(module, capsys):
    import importlib

    main = importlib.import_module(f"baselines.{module}").main
    extra = ["--hidden", "8", "--learning-starts", "50"] if module == "dqn" else []
    main(["--runs", "2", "--minutes", "0.05", *extra])
    assert "final proficiency" in capsys.readouterr().out


def test_dqn_runs_as_python_dash_m():
    # `python -m` runs the module top to bottom: main() must come after everything it calls.
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-m", "neorl_torch.baselines.dqn", "--runs", "1", "--minutes", "0.05",
         "--hidden", "8", "--learning-starts", "50", "--observation", "nres"],
        capture_output=True, text=True, timeout=300,
    )
    assert out.returncode == 0, out.stderr
    assert "final proficiency" in out.stdout


# ---------------------------------------------------------------------------- water maze
#: A small pixel DQN that takes gradient steps within a 0.05-minute chunk.
SMALL_PIXELS = {**SMALL_DQN, "observation": "pixels", "conv_channels": 4, "conv_hidden": 16}


def _maze_request(kind: str, params: dict, runs: int = 2, minutes: float = 0.05, **kw
                  ) -> ChunkRequest:
    from neorl_torch.envs.watermaze import WaterMazeConfig

    return _request(kind, params, runs=runs, minutes=minutes, task="watermaze",
                    world=WaterMazeConfig(), **kw)


@pytest.mark.parametrize(("kind", "params"), [("dqn", SMALL_PIXELS), ("random", {})],
                         ids=["dqn-pixels", "random"])
def test_maze_baselines_return_reward_bins_reaches_and_escape_latency(kind, params):
    progress = []
    result = run_chunk(_maze_request(kind, params, progress=progress.append))
    assert result.rewards.shape == (2, 15)
    # No creeps: "green" counts the platform reaches (+1 each), "red" is 0.
    assert result.green.shape == result.red.shape == (2, 15)
    assert not result.red.any()
    np.testing.assert_array_equal(result.rewards.sum(1), result.green.sum(1))
    assert set(result.metrics) == {"escape_latency_s"}
    assert result.metrics["escape_latency_s"].shape == (2,)
    assert result.agent_steps_per_second > 0
    assert progress and progress[-1] == pytest.approx(0.05)


def test_chase_on_the_maze_steers_at_the_platform_far_faster_than_random():
    chase = run_chunk(_maze_request("chase", {}, runs=2, minutes=0.5))
    rand = run_chunk(_maze_request("random", {}, runs=2, minutes=0.5))
    # Straight at the platform from the edge: well under a second per trial.
    assert chase.rewards.sum(1).min() / 30 > 1.5 > 0.5 > rand.rewards.sum(1).max() / 30
    assert np.nanmax(chase.metrics["escape_latency_s"]) < 0.8


def test_maze_arms_keep_every_trials_latency_timeouts_included():
    from neorl_torch.envs.watermaze import WaterMazeConfig

    # A 1 s timeout: random actions time out often; each trial's latency is its length.
    world = WaterMazeConfig(trial_timeout_seconds=1.0)
    result = run_chunk(_request("random", {}, runs=2, minutes=0.5, task="watermaze", world=world))
    for r in range(2):
        trials = result.trials[r]
        reaches = int(result.green[r].sum())
        assert trials.size >= 29 and trials.size >= reaches
        assert (trials <= 1.0 + 1e-9).all() and (trials > 0).all()
        # Timed-out trials last exactly the timeout; the others are the reaches.
        assert int((trials < 1.0 - 1e-9).sum()) <= reaches
        assert trials.sum() <= 30.0 + 1e-9


def test_maze_escape_latency_is_the_mean_of_the_trials_ending_in_the_last_tenth():
    from neorl_torch.baselines.scripted import RandomPolicy
    from neorl_torch.envs.watermaze import (
        REACHED,
        TRIAL_STEPS,
        WaterMazeConfig,
        WaterMazeTorchEnv,
        escape_latencies,
    )

    maze, minutes = WaterMazeConfig(), 0.5
    result = run_chunk(_maze_request("random", {}, runs=3, minutes=minutes))
    # The same runs by hand: their mazes and their random actions, step by step.
    env = WaterMazeTorchEnv(3, maze, seed=3, world_ids=[0, 1, 2])
    policy = RandomPolicy(3, [0, 1, 2])
    td, reached, steps = env.reset(), [], []
    for _ in range(round(minutes * 60 * maze.steps_per_second)):
        td.set(keys.ACTION, policy(td))
        td = env.step(td).get(keys.NEXT)
        reached.append(td.get(REACHED))
        steps.append(td.get(TRIAL_STEPS))
    reached, steps = torch.stack(reached, 1).numpy(), torch.stack(steps, 1).numpy()
    np.testing.assert_array_equal(result.green.sum(1), reached.sum(1))
    expected = []
    for r, latencies in enumerate(escape_latencies(reached, steps, maze.dt)):
        ends = (np.flatnonzero(reached[r]) + 1) * maze.dt  # game second each trial ended
        late = latencies[ends >= 0.9 * minutes * 60]
        expected.append(late.mean() if late.size else np.nan)
    assert reached.sum() > 0
    np.testing.assert_allclose(result.metrics["escape_latency_s"], expected)


def _maze_pixels(runs: int, n: int = 6) -> torch.Tensor:
    """Pixel observations [n, runs, 1, 32, 32] of real mazes."""
    from neorl_torch.envs.watermaze import PIXELS, WaterMazeTorchEnv

    env = WaterMazeTorchEnv(runs, seed=0)
    td = env.reset()
    frames = []
    for _ in range(n):
        td.set(keys.ACTION, torch.randint(0, 4, (runs,)))
        td = env.step(td).get(keys.NEXT)
        frames.append(td.get(PIXELS))
    return torch.stack(frames)


def test_dqn_pixel_networks_are_independent_across_runs():

    from neorl_torch.baselines.dqn import Args, make_q_network
    from neorl_torch.envs.watermaze import PIXELS, WaterMazeConfig

    runs, args = 3, Args(observation="pixels", conv_channels=4, conv_hidden=8)
    actor = make_q_network(args, WaterMazeConfig(), list(range(runs)), seed=0)
    frames = _maze_pixels(runs)
    # Run 0's action values do not change when the other runs see other images.
    values = actor.module[0](frames)
    assert values.shape == (6, runs, 4)
    torch.testing.assert_close(
        actor.module[0](torch.cat([frames[:, :1], 1 - frames[:, 1:]], dim=1))[:, 0], values[:, 0]
    )
    # The gradient of run 0's loss touches only run 0's parameters (uint8 frames, as replayed).
    stored = (frames * 255).round().to(torch.uint8)
    params = _run0_loss_gradients(actor, _transitions(PIXELS, stored), double_dqn=True)
    assert len(params) == 8  # 2 convolutions and 2 dense layers, weight and bias each
    # A run's initial network does not depend on the chunk it is in.
    alone = make_q_network(args, WaterMazeConfig(), [1], seed=0)
    for a, b in zip(actor.parameters(), alone.parameters(), strict=True):
        torch.testing.assert_close(a[1], b[0])


def test_dqn_decisions_end_at_a_reach_and_drop_the_rewards_after_it():
    from tensordict import TensorDict

    from neorl_torch.baselines.dqn import decisions

    R, T = 1, 10
    terminated = torch.zeros(R, T, 1, dtype=torch.bool)
    terminated[0, 2] = True  # a reach at the third step of the first decision
    data = TensorDict(
        {
            "pixels": torch.arange(T).expand(R, T).unsqueeze(-1).float(),
            keys.ACTION: torch.zeros(R, T, dtype=torch.long),
            keys.NEXT: {
                "pixels": torch.arange(1, T + 1).expand(R, T).unsqueeze(-1).float(),
                keys.REWARD: torch.zeros(R, T, 1).index_fill_(1, torch.tensor([2, 4, 9]), 1.0),
                keys.TERMINATED: terminated,
                keys.DONE: terminated.clone(),
            },
        },
        batch_size=[R, T],
    )
    out = decisions(data, 5, gamma=0.5)
    np.testing.assert_array_equal(out.get("pixels")[0, :, 0], [0, 5])
    np.testing.assert_allclose(out.get((keys.NEXT, keys.REWARD))[0, :, 0], [0.25, 0.0625])
    np.testing.assert_array_equal(out.get((keys.NEXT, keys.TERMINATED))[0, :, 0], [True, False])
    np.testing.assert_array_equal(out.get((keys.NEXT, keys.DONE))[0, :, 0], [True, False])


@pytest.mark.parametrize(
    ("kind", "params", "task", "message"),
    [
        ("dqn", {"observation": "pixels"}, "waterworld",
         "DQN.observation='pixels' reads the water maze's image and needs task "
         "'watermaze', got task='waterworld'"),
        ("dqn", {"observation": "vector"}, "watermaze",
         "DQN.observation='vector' reads WaterWorld's creeps and needs task 'waterworld'"),
        ("dqn", {"observation": "nres"}, "watermaze",
         "DQN.observation='nres' reads WaterWorld's creeps"),
        ("dqn", {}, "watermaze", "on task 'watermaze' use params.observation='pixels'"),
        ("linear-q", {}, "watermaze", "DQN: kind 'linear-q' (its NRES features read the creeps) "
         "runs on task 'waterworld' only, got task='watermaze'"),
        ("random", {}, "gridworld", "DQN: task must be one of ['waterworld', 'watermaze'], got "
         "task='gridworld'"),
        ("dqn", {"observation": "pixels"}, "gridworld", "DQN: task must be one of"),
    ],
)
def test_baselines_reject_a_task_they_cannot_run(kind, params, task, message):
    from neorl_torch.envs.watermaze import WaterMazeConfig

    world = WaterMazeConfig() if task == "watermaze" else WaterWorldConfig()
    request = ChunkRequest(arm="DQN", kind=kind, params=params, run_ids=[0], seed=0, minutes=0.05,
                           world=world, task=task)
    with pytest.raises(ConfigError, match=re.escape(message)):
        run_chunk(request)


def test_dqn_pixels_runs_as_a_script_on_the_maze(capsys):
    from neorl_torch.baselines.dqn import main

    main(["--task", "watermaze", "--observation", "pixels", "--runs", "2", "--minutes", "0.05",
          "--conv-channels", "4", "--conv-hidden", "8", "--learning-starts", "50"])
    out = capsys.readouterr().out
    assert "final proficiency" in out and "escape_latency_s" in out
