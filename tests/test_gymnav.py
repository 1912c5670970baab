"""The Gymnasium state-space study: Acrobot's tip, the measures, a tiny run end to end."""

import json
import math

import numpy as np
import pytest
import torch

from neorl_torch.gymnav.envs import TASKS, AcrobotTip, task_for
from neorl_torch.gymnav.learners import DQNLearner, DQNOptions, LinearQLearner, NeoRLLearner
from neorl_torch.gymnav.loop import EpisodeLoop
from neorl_torch.gymnav.study import episodes_to_solve, main, parse_options
from neorl_torch.nres.box import BoxModality, in_region

CAR = TASKS["mountain-car"]


def _car_tiles(resolutions=(3, 5)):
    return BoxModality(2, CAR.dims, ((-1.2, -0.07), (0.6, 0.07)), region=CAR.goal,
                       names=CAR.names, resolutions=resolutions)


def test_acrobot_tip_coordinates_by_hand():
    wrapper = AcrobotTip.__new__(AcrobotTip)  # observation() needs no env
    hanging = wrapper.observation(np.array([1, 0, 1, 0, 0.5, -0.5], dtype=np.float32))
    assert hanging[6:].tolist() == pytest.approx([0.0, 0.0, 0.0, -2.0])  # straight down
    # t1 = pi / 2 (first link horizontal, to +x), t2 = pi / 2 (second link then points up).
    bent = wrapper.observation(np.array([0, 1, 0, 1, 0, 0], dtype=np.float32))
    assert bent[6:].tolist() == pytest.approx([math.pi / 2, math.pi / 2, 1.0, 1.0], abs=1e-6)
    up = wrapper.observation(np.array([-1, 0, 1, 0, 0, 0], dtype=np.float32))
    assert up[9] == pytest.approx(2.0)  # tip above the line (y > 1): the goal region
    assert in_region(torch.tensor([up]), AcrobotTip.NAMES, TASKS["acrobot"].goal).item()


def test_episodes_to_solve_by_hand():
    steps = np.array([[900] * 5 + [150] * 20, [900] * 25])
    # Run 0: the 10 episodes ending at e (1-based) hold max(0, 5 - (e - 10)) episodes of 900:
    # e = 14 -> (900 + 9 * 150) / 10 = 225 > 200; e = 15 -> 150. Run 1 never solves.
    solve = episodes_to_solve(steps, 200)
    assert solve[0] == 15 and math.isnan(solve[1])


def test_options_parse_and_refuse_unknown_keys():
    assert parse_options("alpha=0.5,coupling=all-maps,learn_every=10", ("alpha", "coupling",
                         "learn_every"), "--neorl") == {"alpha": 0.5, "coupling": "all-maps",
                                                        "learn_every": 10}
    with pytest.raises(ValueError, match="--neorl: 'beta=1' is not key=value with a key of"):
        parse_options("beta=1", ("alpha",), "--neorl")


def test_unknown_env_is_refused_by_name():
    with pytest.raises(ValueError, match="neither a named task"):
        task_for("NoSuchEnv-v9")
    with pytest.raises(ValueError, match="needs a Discrete action space"):
        task_for("Pendulum-v1")


@pytest.mark.parametrize("kind", ["neorl", "linear-q", "dqn"])
def test_run_r_alone_equals_run_r_in_a_batch(kind):
    def learner(runs):
        tiles = _car_tiles()
        if kind == "neorl":
            return NeoRLLearner(tiles, runs, 3, 7, initial_value=1.0, coupling="all-maps",
                                alpha=0.5, learn_every=5)
        if kind == "linear-q":
            return LinearQLearner(tiles, runs, 3, 7, epsilon=0.1)
        return DQNLearner(tiles, runs, 3, 7, DQNOptions(hidden=8, learning_starts=5,
                                                        target_every=7, buffer_size=50))

    both = EpisodeLoop(CAR, 2, seed=7, max_episode_steps=30).run(learner(2), 2)
    alone = EpisodeLoop(CAR, 1, seed=7, max_episode_steps=30).run(learner(1), 2)
    assert both.steps.shape == (2, 2) and (both.steps <= 30).all()
    assert np.array_equal(both.steps[:1], alone.steps)
    assert np.array_equal(both.returns[:1], alone.returns)


def test_linear_q_update_by_hand():
    tiles = _car_tiles((2,))
    q = LinearQLearner(tiles, 1, 3, 0, alpha=0.5, gamma=1.0)
    obs = torch.tensor([[-0.5, 0.0]])
    q.learn(obs, torch.tensor([2]), torch.tensor([-1.0]), obs.clone(), torch.tensor([False]),
            torch.tensor([True]))
    # delta = -1 + max Q(s') - Q(s, 2) = -1: W[f, 2] += 0.5 * -1 (n = 1 active feature).
    phi = tiles.features(_td(obs))[0, 0]
    assert q.weights[0, phi, 2].tolist() == [-0.5]
    q.learn(obs, torch.tensor([2]), torch.tensor([-1.0]), obs.clone(), torch.tensor([False]),
            torch.tensor([False]))  # an inactive run learns nothing
    assert q.weights[0, phi, 2].tolist() == [-0.5]


def _td(obs):
    from tensordict import TensorDict

    return TensorDict({"observation": obs}, batch_size=obs.shape[:1])


def test_neorl_initial_value_makes_every_ovf_start_there():
    learner = NeoRLLearner(_car_tiles(), 1, 3, 0, initial_value=1.0, coupling="all-maps")
    layer = learner.agent.layers["box"]
    phi = learner.modality.features(_td(torch.tensor([[0.0, 0.01]])))
    values = layer.values(phi)  # [R, S, A, K]
    assert torch.allclose(values, torch.ones_like(values))


def test_the_study_command_end_to_end(tmp_path):
    code = main(["--env", "mountain-car", "--runs", "2", "--episodes", "2", "--switch-episodes",
                 "1", "--arms", "neorl,linear-q", "--resolutions", "3,5",
                 "--max-episode-steps", "40", "--seed", "3", "--out", str(tmp_path)])
    assert code == 0
    saved = json.loads((tmp_path / "episodes.json").read_text())
    assert set(saved["arms"]) == {"neoRL", "linear Q"}
    phases = saved["arms"]["neoRL"]
    assert np.array(phases[0]["steps"]).shape == (2, 2) and np.array(phases[1]["steps"]).shape \
        == (2, 1)
    assert "| neoRL |" in (tmp_path / "table.md").read_text()
    assert (tmp_path / "steps.png").stat().st_size > 0


def test_the_study_command_refuses_bad_options(tmp_path, capsys):
    assert main(["--arms", "neorl,ppo", "--out", str(tmp_path)]) == 2
    assert "--arms: ['ppo'] not among" in capsys.readouterr().err
