"""Saved PPO agents: the payloads a chunk hands back and :class:`SavedPPO`, which loads them.

Format: :mod:`neorl_torch.train.agent_file` (docs/agent-files.md); what each PPO file holds:
docs/ppo.md.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictSequential

from neorl_torch import keys
from neorl_torch.baselines.dqn import ActionRepeat
from neorl_torch.baselines.ppo import (
    LOG_PROB,
    LOGITS,
    Args,
    CategoricalDraw,
    PPOLearner,
    make_networks,
)
from neorl_torch.train.chunks import ChunkRequest
from neorl_torch.train.saved_agent import SavedAgent


def saved_config(request: ChunkRequest) -> dict[str, Any]:
    """The JSON-able config of a PPO arm's saved agents (:mod:`neorl_torch.train.agent_file`)."""
    return {"kind": "ppo", "arm": request.arm, "task": request.task, "params": request.params,
            "world": dataclasses.asdict(request.world), "seed": int(request.seed),
            "minutes": float(request.minutes)}


def ppo_payloads(policy: ActionRepeat, draw: CategoricalDraw, learner: PPOLearner,
                 config: dict[str, Any], run_ids: list[int], steps: int) -> list[dict[str, Any]]:
    """One saved-agent payload per run.

    Per run: its networks (``policy.*``, ``value.*``), Adam's moments and the decision held
    (``held.*``); shared: the counters (:meth:`PPOLearner.saved_state`, the draws).
    """
    from neorl_torch.train.agent_file import make_payload

    policy_net = policy.policy[0]
    value_net = learner.value
    per_run = {f"policy.{n}": p.detach() for n, p in policy_net.named_parameters()}
    per_run.update({f"value.{n}": p.detach() for n, p in value_net.named_parameters()})
    if policy._held is not None:
        per_run.update({f"held.{k}": policy._held.get(k) for k in (LOGITS, keys.ACTION, LOG_PROB)})
    adam, shared = learner.saved_state()
    shared = {**shared, "draw_calls": torch.tensor(draw.calls),
              "repeat_calls": torch.tensor(policy.calls)}
    per_run.update(adam)
    return [make_payload(config, run, steps, {k: v[r] for k, v in per_run.items()}, shared)
            for r, run in enumerate(run_ids)]


class SavedPPO(SavedAgent):
    """Saved PPO runs: their policies, acting and learning on as the live ones.

    They act stochastically from the saved draw streams and keep learning (value networks,
    Adam's state, counters), starting a fresh rollout at the load.
    """

    def build(self, state: dict[str, torch.Tensor], shared: dict[str, torch.Tensor]) -> Any:
        """The saved config's networks with the saved weights, the learner where it was."""
        args = Args(**self.config["params"])
        policy_net, value_net = make_networks(args, self.world(), self.run_ids,
                                              self.config["seed"])
        learner = PPOLearner(args, policy_net, value_net, self.config["seed"], self.run_ids,
                             self.task == "watermaze", self.world().steps_per_second)
        named = {f"policy.{n}": p for n, p in policy_net.named_parameters()}
        named.update({f"value.{n}": p for n, p in value_net.named_parameters()})
        adam, _ = learner.saved_state()
        held = {k: v for k, v in state.items() if k.startswith("held.")}
        self.fit({**{k: p.detach() for k, p in named.items()}, **adam},
                 {k: v for k, v in state.items() if k not in held})
        with torch.no_grad():
            for name, p in named.items():
                p.copy_(state[name])
        learner.load_state(state, shared)
        draw = CategoricalDraw(self.config["seed"], self.run_ids)
        draw.calls = int(shared["draw_calls"])
        policy = ActionRepeat(TensorDictSequential(policy_net, draw), args.action_repeat)
        policy.calls = int(shared["repeat_calls"])
        if held:
            policy._held = TensorDict({k[len("held."):]: v for k, v in held.items()},
                                      batch_size=[self.num_runs])
        self.args, self.learner, self.value_net = args, learner, value_net
        self.learning, self._step, self._pending = True, self.steps, None
        return policy

    def learn(self, batch: TensorDictBase) -> None:
        """Learn from steps [R, T] this policy acted: whole decisions only (as ``SavedDQN``)."""
        if not self.learning:
            return
        repeat = self.args.action_repeat
        batch = batch.select(*self.learner.batch_keys)
        if self._pending is None:  # the steps before the batch's first decision are left out
            batch = batch[:, (batch.shape[1] - self.policy.calls) % repeat:]
        else:
            batch = torch.cat([self._pending, batch], dim=1)
        whole = batch.shape[1] // repeat * repeat
        self._pending = batch[:, whole:] if whole < batch.shape[1] else None
        if whole:
            self.learner.observe(batch[:, :whole], self._step)
            self._step += whole

    @torch.no_grad()
    def values_at(self, run: int, states: TensorDictBase) -> torch.Tensor:
        """Run ``run``'s state value V(s) at N states, in every one of the A columns [N, A]."""
        x = states.get(self.value_net.in_keys[0])
        N, R = x.shape[0], self.num_runs
        value = self.value_net.module(x.unsqueeze(1).expand(N, R, *x.shape[1:]))[:, run]
        return value.expand(N, 4).clone()
