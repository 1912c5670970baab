"""benchmarks/arm_speed.py: its phase timers count what they wrap and put every function back."""

import runpy
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]
ARM_SPEED = runpy.run_path(str(REPO / "benchmarks" / "arm_speed.py"), run_name="arm_speed")


class _Counter:
    def twice(self, x):
        return 2 * x


def test_phase_timers_count_calls_and_restore_the_original():
    timers = ARM_SPEED["PhaseTimers"]()
    original = _Counter.twice
    timers.wrap(_Counter, "twice", "doubling")
    assert [_Counter().twice(i) for i in range(3)] == [0, 2, 4]
    assert timers.calls == {"doubling": 3}
    assert timers.get("doubling") >= 0.0
    timers.restore()
    assert _Counter.twice is original


def test_ppo_profile_counts_every_gradient_step_and_puts_torch_back():
    from torchrl.objectives import ClipPPOLoss

    from neorl_torch.baselines import dqn, ppo
    from neorl_torch.envs import WaterWorldConfig
    from neorl_torch.train.chunks import ChunkRequest
    from neorl_torch.train.recorder import Recorder

    before = (torch.Tensor.backward, torch.optim.Adam.step, ClipPPOLoss.forward,
              ppo.make_gae, ppo.clip_grad_norm_per_run, dqn.ActionRepeat.forward,
              ppo.PPOLearner.update, Recorder.record, Recorder.start)
    # 0.1 game minute = 300 game steps = 3 rollouts of 100 steps (20 decisions each), each
    # update 2 epochs x 2 minibatches: 12 gradient steps, 3 GAE passes, 60 decisions
    request = ChunkRequest(arm="t", kind="ppo", run_ids=[0, 1], seed=3, minutes=0.1,
                           world=WaterWorldConfig(),
                           params={"observation": "vector", "rollout_steps": 100, "epochs": 2,
                                   "minibatches": 2})
    rows = {phase: (seconds, calls) for phase, seconds, calls in
            ARM_SPEED["profile_ppo"](request)}
    assert rows["update: ClipPPOLoss forward"][1] == 12
    assert rows["update: backward"][1] == 12
    assert rows["update: Adam step"][1] == 12
    assert rows["update: per-run gradient clip"][1] == 12
    assert rows["update: GAE"][1] == 3
    assert rows["collector: policy (networks, draws, ActionRepeat)"][1] >= 300
    # an inner phase counted twice (or timed outside its parent) leaves a parent's rest below 0
    assert all(seconds >= 0 for seconds, _ in rows.values()), rows
    after = (torch.Tensor.backward, torch.optim.Adam.step, ClipPPOLoss.forward,
             ppo.make_gae, ppo.clip_grad_norm_per_run, dqn.ActionRepeat.forward,
             ppo.PPOLearner.update, Recorder.record, Recorder.start)
    assert after == before
