"""DQN's exploration schedule and the lean loop's discount, against hand-computed values.

The lean and Collector loops are twins and share these pieces, so comparing them cannot see a
bug in either: these tests hold them to numbers worked out by hand, at non-default settings.
"""

import numpy as np
import pytest
import torch

from neorl_torch.baselines import dqn_lean
from neorl_torch.baselines.dqn import linear_schedule, run
from neorl_torch.envs import WaterWorldConfig
from neorl_torch.train.chunks import ChunkRequest


def test_linear_schedule_falls_linearly_then_holds_its_end():
    # 0.9 -> 0.1 over 200 steps: 0.9 - 0.8 t / 200 until t = 200, then 0.1 for good
    assert linear_schedule(0.9, 0.1, 200, 0) == pytest.approx(0.9)
    assert linear_schedule(0.9, 0.1, 200, 50) == pytest.approx(0.7)
    assert linear_schedule(0.9, 0.1, 200, 200) == pytest.approx(0.1)
    for t in (201, 400, 10_000):  # past the duration: held at the end, never below it
        assert linear_schedule(0.9, 0.1, 200, t) == pytest.approx(0.1)
    assert linear_schedule(0.9, 0.1, 0, 5) == 0.1  # no duration: the end at once


def test_the_lean_loop_holds_epsilon_at_its_end_after_epsilon_minutes(monkeypatch):
    # The loop's epsilon per batch, read where the loop sets it (the explorer's eps).
    seen = []
    real = dqn_lean.linear_schedule
    monkeypatch.setattr(dqn_lean, "linear_schedule",
                        lambda *a: seen.append(real(*a)) or seen[-1])
    world = WaterWorldConfig()
    request = ChunkRequest(arm="DQN", kind="dqn", run_ids=[0], seed=2, minutes=0.1, world=world,
                           params={"observation": "nres", "hidden": 8, "epsilon_start": 0.8,
                                   "epsilon_end": 0.2, "epsilon_minutes": 0.02,
                                   "learning_starts": 10_000})
    run(request)
    assert seen[0] == pytest.approx(0.8)
    steps = 0.02 * 60 * world.steps_per_second  # epsilon reaches its end after these steps
    assert len(seen) > 2 and steps < 0.1 * 60 * world.steps_per_second
    assert min(seen) == pytest.approx(0.2)  # never below epsilon_end
    assert seen[-1] == pytest.approx(0.2)


def test_the_lean_loop_discounts_by_the_configured_gamma(monkeypatch):
    # gamma 0.5, a decision every 2 steps: the learner's target discount is 0.5 ** 2 = 0.25,
    # and each stored decision reward is r_t + 0.5 r_(t+1).
    made = []

    class Recording(dqn_lean.FusedLearner):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            made.append(self)
            self.rewards = []

        def learn(self, inputs, actions, rewards):
            self.rewards.append(rewards.clone())
            return super().learn(inputs, actions, rewards)

    monkeypatch.setattr(dqn_lean, "FusedLearner", Recording)
    request = ChunkRequest(arm="DQN", kind="dqn", run_ids=[0, 1], seed=4, minutes=0.1,
                           world=WaterWorldConfig(),
                           params={"observation": "nres", "hidden": 8, "gamma": 0.5,
                                   "action_repeat": 2, "learning_starts": 100,
                                   "batch_size": 512})
    result = run(request)
    (learner,) = made
    assert learner.gamma == pytest.approx(0.25)
    # every decision reward is a sum r_t + 0.5 r_(t+1) of two step rewards each in {-1, 0, 1}
    stored = torch.cat([r.flatten() for r in learner.rewards]).numpy()
    assert stored.size > 0
    allowed = np.array([a + 0.5 * b for a in (-1, 0, 1) for b in (-1, 0, 1)])
    assert np.abs(stored[:, None] - allowed[None]).min(1).max() < 1e-6
    assert result.rewards.shape[0] == 2
