"""Saved DQN agents: the file format, the payloads a chunk hands back, and :class:`SavedDQN`.

An agent file (:mod:`neorl_torch.train.agent_file`) of a DQN run holds, per run, its Q-network's
parameters (``<name>``), the decision its policy holds (``held.*``) and, in format version 2, the
learner's state: target networks (``target.<name>``), Adam's moments (``adam.exp_avg.<name>``,
``adam.exp_avg_sq.<name>``), optionally the replay (``replay.*``, oldest first, with
``replay.priority`` under prioritized replay) and the n-step decisions still waiting
(``pending.*``); shared by the runs: epsilon, the draw counters, ``adam.step``, ``updates``,
``updates_due``, the replay's sampling stream and ``replay.from``. Both loops, the reference
(:mod:`~neorl_torch.baselines.dqn_reference`) and its compiled twin
(:mod:`~neorl_torch.baselines.dqn_lean`), write the same entries; version-1 files (the
Q-networks only) still load, as agents that act without learning.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictSequential

from neorl_torch import keys
from neorl_torch.baselines.dqn_config import Args
from neorl_torch.baselines.dqn_policy import ActionRepeat, EpsilonGreedy, linear_schedule
from neorl_torch.baselines.dqn_reference import DQNLearner, make_q_network
from neorl_torch.baselines.dqn_transitions import replay_capacity
from neorl_torch.envs.watermaze import PIXELS
from neorl_torch.train.chunks import ChunkRequest
from neorl_torch.train.saved_agent import SavedAgent


# ---------------------------------------------------------------------------- FILE FORMAT
def learner_state(actor: Any, target: dict[str, torch.Tensor], optimizer: torch.optim.Adam,
                  updates: int, updates_due: float, generator: torch.Generator,
                  replay_from: int, replay: dict[str, torch.Tensor] | None,
                  moments: dict[str, tuple[torch.Tensor, torch.Tensor]] | None = None,
                  ) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """A DQN learner's state as saved (:meth:`DQNLearner.saved_state`; the lean loop's too).

    Args:
        actor: the Q-networks; ``optimizer`` holds Adam's state of their parameters.
        target (dict): the target networks' tensor of each parameter name of ``actor``.
        optimizer: Adam over the actor's parameters.
        updates (int): gradient steps made.
        updates_due (float): the fraction of a gradient step due (``train_every``).
        generator: the replay's sampling stream.
        replay_from (int): the game step the replay started filling.
        replay (dict, optional): :func:`replay_tensors` of the replay; None leaves it out.
        moments (dict, optional): Adam's moments (exp_avg, exp_avg_sq) by parameter name, of
            parameters that ``optimizer`` does not update (the lazy first layer's).
    """
    per_run: dict[str, torch.Tensor] = {}
    adam_step = torch.zeros((), dtype=torch.float32)
    for name, p in actor.named_parameters():
        per_run[f"target.{name}"] = target[name].detach()
        state = optimizer.state.get(p, {})
        if moments is not None and name in moments:
            state = {"exp_avg": moments[name][0], "exp_avg_sq": moments[name][1]}
        for moment in ("exp_avg", "exp_avg_sq"):
            per_run[f"adam.{moment}.{name}"] = state.get(moment, torch.zeros_like(p)).detach()
        if "step" in state:
            adam_step = state["step"].detach().cpu().to(torch.float32).reshape(())
    shared = {"adam.step": adam_step,
              "updates": torch.tensor(int(updates)),
              "updates_due": torch.tensor(float(updates_due), dtype=torch.float64),
              "replay.generator": generator.get_state(),
              "replay.from": torch.tensor(int(replay_from))}
    return {**per_run, **(replay or {})}, shared


#: A prioritized replay's saved priorities (p^alpha per item, [R, n], oldest first).
PRIORITY_ENTRY = "replay.priority"
#: Prefixes of the saved replay's items and of the n-step decisions waiting to be stored
#: (``pending.state``, ... as ``replay.*``, [R, n_step - 1, ...]).
REPLAY, PENDING = "replay.", "pending."
#: A saved replay's entries and the keys of a replay item they hold.
REPLAY_ENTRIES = {"replay.state": None, "replay.action": (keys.ACTION,),
                  "replay.next_state": None, "replay.reward": (keys.NEXT, keys.REWARD),
                  "replay.done": (keys.NEXT, keys.DONE),
                  "replay.terminated": (keys.NEXT, keys.TERMINATED)}


def replay_tensors(items: TensorDictBase, obs_key: str) -> dict[str, torch.Tensor]:
    """Replay items [n, R] as per-run tensors [R, n, ...] (the ``replay.*`` entries).

    ``replay.state`` and ``replay.next_state`` are the observations the network reads (float32
    vectors on WaterWorld, uint8 images on the water maze), ``replay.action`` the decision
    (int64), ``replay.reward`` its discounted reward (float32), ``replay.done`` and
    ``replay.terminated`` whether it ended a trial (bool).
    """
    out = {}
    for name, key in REPLAY_ENTRIES.items():
        if name == "replay.state":
            key = (obs_key,)
        elif name == "replay.next_state":
            key = (keys.NEXT, obs_key)
        value = items.get(key)
        if name in ("replay.reward", "replay.done", "replay.terminated"):
            value = value.squeeze(-1)
        out[name] = value.transpose(0, 1).detach()
    return out


def pending_tensors(pending: TensorDictBase, obs_key: str) -> dict[str, torch.Tensor]:
    """n-step decisions still waiting [R, P] as ``pending.*`` entries (as ``replay.*``)."""
    items = replay_tensors(pending.transpose(0, 1), obs_key)
    return {PENDING + k[len(REPLAY):]: v for k, v in items.items()}


def replay_items(state: dict[str, torch.Tensor], obs_key: str) -> TensorDictBase:
    """The inverse of :func:`replay_tensors`: items [R, n] from the ``replay.*`` entries."""
    R, n = state["replay.action"].shape[:2]
    return TensorDict({
        obs_key: state["replay.state"], keys.ACTION: state["replay.action"],
        keys.NEXT: {obs_key: state["replay.next_state"],
                    keys.REWARD: state["replay.reward"].unsqueeze(-1),
                    keys.DONE: state["replay.done"].unsqueeze(-1),
                    keys.TERMINATED: state["replay.terminated"].unsqueeze(-1)},
    }, batch_size=[R, n])


def check_replay(path: str, replay: dict[str, torch.Tensor], state: dict[str, torch.Tensor],
                  args: Args, priorities: bool = True) -> None:
    """Refuse saved replay entries that are incomplete or do not agree in their item count.

    ``priorities``: a prioritized arm's replay holds ``replay.priority`` (not its pending
    n-step decisions, which are checked as a replay too).
    """
    from neorl_torch.train.agent_file import AgentFileError

    entries = set(REPLAY_ENTRIES) | ({PRIORITY_ENTRY} if args.prioritized and priorities
                                     else set())
    missing = sorted(entries - set(replay))
    extra = sorted(set(replay) - entries)
    if missing or extra:
        raise AgentFileError(
            f"agent file {path!r} does not fit its config: its replay "
            + (f"lacks {missing[0]!r}" if missing else f"has an unknown tensor {extra[0]!r}")
        )
    counts = {name: t.shape[1] for name, t in replay.items()}  # [R, n, ...] once stacked
    if len(set(counts.values())) != 1:
        raise AgentFileError(
            f"agent file {path!r} is damaged: its replay entries hold different item counts "
            f"{counts}"
        )


# ---------------------------------------------------------------------------- LEARNER STATE
def learner_saved_state(learner: DQNLearner, replay: bool
                        ) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """What continued learning needs, runs first: (per run [R, ...], shared).

    Per run: ``target.<name>`` (the target networks), ``adam.exp_avg.<name>`` and
    ``adam.exp_avg_sq.<name>`` (Adam's moments) for every parameter ``<name>`` of the
    actor and, with ``replay``, the replay's items oldest first (``replay.*``, see
    :func:`replay_tensors`). Shared: ``adam.step``, ``updates``, ``updates_due``,
    ``replay.generator`` (the sampling stream) and ``replay.from``.
    """
    targets = learner.loss_module.target_value_network_params
    named = dict(learner.actor.named_parameters())
    target = {name: targets.get(tuple(name.split("."))) for name in named}
    moments = None
    if learner.lazy:
        name = next(n for n, p in named.items() if p is learner.first)
        moments = {name: tuple(t.view(learner.first.shape) for t in learner.lazy_state)}
    per_run, shared = learner_state(learner.actor, target, learner.optimizer, learner.updates,
                                    learner.updates_due, learner.replay._rng, learner.replay_from,
                                    learner_replay_items(learner) if replay else None, moments)
    if learner.priorities is not None:  # the largest priority each run has seen
        per_run["per.max_priority"] = learner.priorities.max_priority.clone()
    if replay and learner.pending is not None:  # n-step: the decisions still waiting
        per_run.update(pending_tensors(learner.pending, learner.obs_key))
    return per_run, shared

def learner_replay_items(learner: DQNLearner) -> dict[str, torch.Tensor]:
    """The replay's items [R, n, ...], oldest first."""
    n = len(learner.replay)
    if n == 0:
        return {}
    storage = learner.replay.storage._storage
    cursor = learner.replay._writer._cursor
    order = torch.arange(n) if n < learner.replay.storage.max_size else \
        torch.cat([torch.arange(cursor, n), torch.arange(cursor)])
    items = replay_tensors(storage[order.to(storage.device)], learner.obs_key)
    if learner.priorities is not None:  # p^alpha of each item, [R, n]
        items[PRIORITY_ENTRY] = learner.priorities.weighted[order].T.clone()
    return items

def load_learner_state(learner: DQNLearner, state: dict[str, torch.Tensor],
                       shared: dict[str, torch.Tensor], steps: int) -> None:
    """Load :meth:`saved_state` (runs stacked); without a replay it starts empty again."""
    targets = learner.loss_module.target_value_network_params
    named = dict(learner.actor.named_parameters())
    device = next(iter(named.values())).device
    adam_step = shared["adam.step"]
    with torch.no_grad():
        for name, p in named.items():
            targets.get(tuple(name.split("."))).copy_(state[f"target.{name}"])
            if learner.lazy and p is learner.first:  # lazy Adam's moments (its step: updates)
                for moment, kind in zip(learner.lazy_state, ("exp_avg", "exp_avg_sq"),
                                        strict=True):
                    moment.copy_(state[f"adam.{kind}.{name}"].reshape(moment.shape))
            elif float(adam_step) > 0:
                learner.optimizer.state[p] = {
                    "step": adam_step.clone().to(device),
                    "exp_avg": state[f"adam.exp_avg.{name}"].clone().to(device),
                    "exp_avg_sq": state[f"adam.exp_avg_sq.{name}"].clone().to(device),
                }
    learner.updates = int(shared["updates"])
    learner.updates_due = float(shared["updates_due"])
    learner.replay._rng.set_state(shared["replay.generator"].clone())
    if learner.priorities is not None:
        learner.priorities.max_priority = state["per.max_priority"].to(torch.float64).cpu()
    learner.pending = None
    if PENDING + "action" in state:
        learner.pending = replay_items(
            {REPLAY + k[len(PENDING):]: v for k, v in state.items() if k.startswith(PENDING)},
            learner.obs_key).to(device)
    if "replay.state" in state and state["replay.state"].shape[1] > 0:
        items = replay_items(state, learner.obs_key).transpose(0, 1)  # [n, R]
        keep = learner.replay.storage.max_size
        written = learner.replay.extend(items[-keep:].to(device))
        if learner.priorities is not None:
            learner.priorities.weighted[torch.as_tensor(written).cpu()] = \
                state[PRIORITY_ENTRY][:, -keep:].T.to(torch.float64).cpu()
        learner.replay_from = int(shared["replay.from"])
    else:
        learner.replay_from = int(steps)
    if learner.args.target_every > 0:  # HardUpdate copies when its counter comes round
        learner.target_updater.counter = learner.updates % learner.args.target_every


# ---------------------------------------------------------------------------- SAVED AGENTS
def saved_config(request: ChunkRequest) -> dict[str, Any]:
    """The JSON-able config of a DQN arm's saved agents (:mod:`neorl_torch.train.agent_file`)."""
    import dataclasses

    return {"kind": "dqn", "arm": request.arm, "task": request.task, "params": request.params,
            "world": dataclasses.asdict(request.world), "seed": int(request.seed),
            "minutes": float(request.minutes)}


def dqn_payloads(policy: ActionRepeat, explore: EpsilonGreedy, config: dict[str, Any],
                 run_ids: list[int], steps: int,
                 learner: tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]] | None = None,
                 ) -> list[dict[str, Any]]:
    """One saved-agent payload per run: its Q-network, exploration and learner state.

    Args:
        policy (ActionRepeat): the acting policy (the Q-networks and the held decision).
        explore (EpsilonGreedy): its exploration (epsilon and the draws made).
        config (dict): the saved config (:func:`saved_config`).
        run_ids (list[int]): the runs, in batch order.
        steps (int): game steps learned.
        learner: :meth:`DQNLearner.saved_state` (or the lean loop's the same): per-run tensors
            [R, ...] (target networks, Adam's moments, optionally the replay) and the shared
            counters; None saves an agent that acts only.
    """
    from neorl_torch.train.agent_file import make_payload

    actor = policy.policy[0]
    params = {name: p.detach() for name, p in actor.named_parameters()}
    held = {} if policy._held is None else {
        f"held.{k}": policy._held.get(k) for k in (keys.ACTION, "action_value",
                                                   "chosen_action_value")
    }
    per_run, learner_shared = learner if learner is not None else ({}, {})
    shared = {"epsilon": torch.tensor(float(explore.eps), dtype=torch.float64),
              "explore_calls": torch.tensor(explore.calls),
              "repeat_calls": torch.tensor(policy.calls), **learner_shared}
    per_run = {**params, **held, **per_run}
    return [make_payload(config, run, steps, {k: v[r] for k, v in per_run.items()}, shared)
            for r, run in enumerate(run_ids)]


class SavedDQN(SavedAgent):
    """Saved DQN runs: their Q-networks, epsilon-greedy at the epsilon they ended with.

    They keep learning (``can_learn``) when the file holds the learner's state (format
    version 2: target networks, Adam's moments, counters, optionally the replay), as the
    Collector loop does (:class:`DQNLearner`) with epsilon going on along its schedule; a
    version-1 file holds the Q-networks only, and its agents act without learning.
    Without a saved replay the learner fills a new one and waits ``learning_starts`` game
    steps before its first gradient step, as at the start of training.
    """

    def build(self, state: dict[str, torch.Tensor], shared: dict[str, torch.Tensor]) -> Any:
        """Q-networks of the saved config with the saved weights; exploration where it was."""
        args = Args(**self.config["params"])
        actor = make_q_network(args, self.world(), self.run_ids, self.config["seed"])
        params = dict(actor.named_parameters())
        held = {k: v for k, v in state.items() if k.startswith("held.")}
        replay = {k: v for k, v in state.items() if k.startswith((REPLAY, PENDING))}
        expected = {k: p.detach() for k, p in params.items()}
        self.can_learn = any(k.startswith("target.") for k in state)
        if self.can_learn:
            for name, p in params.items():
                for prefix in ("target.", "adam.exp_avg.", "adam.exp_avg_sq."):
                    expected[prefix + name] = p.detach()
            if args.prioritized:
                expected["per.max_priority"] = torch.ones(self.num_runs, dtype=torch.float64)
        self.fit(expected, {k: v for k, v in state.items() if k not in held and k not in replay})
        pending = {k: v for k, v in replay.items() if k.startswith(PENDING)}
        replay = {k: v for k, v in replay.items() if k.startswith(REPLAY)}
        self.has_replay = bool(replay)
        if replay:
            check_replay(self.paths[0], replay, state, args)
        if pending:
            check_replay(self.paths[0], {REPLAY + k[len(PENDING):]: v
                                          for k, v in pending.items()}, state, args, False)
        with torch.no_grad():
            for name, p in params.items():
                p.copy_(state[name])
        actor.to(self.device)
        explore = EpsilonGreedy(self.config["seed"], self.run_ids)
        explore.eps = float(shared["epsilon"])
        explore.calls = int(shared["explore_calls"])
        policy = ActionRepeat(TensorDictSequential(actor, explore), args.action_repeat)
        policy.calls = int(shared["repeat_calls"])
        if held:
            policy._held = TensorDict(
                {k[len("held."):]: v for k, v in held.items()}, batch_size=[self.num_runs]
            )
        self.network = actor.module[0].module
        self.observation_key = PIXELS if args.observation == "pixels" else keys.OBSERVATION
        self.args, self.explore, self.learner = args, explore, None
        self.learning = self.can_learn
        self._step, self._pending = self.steps, None
        if self.can_learn:
            world = self.world()
            self.learner = DQNLearner(
                args, actor, replay_capacity(args, self.config["minutes"], world),
                self.config["seed"], self.task == "watermaze", self.device,
                world.steps_per_second, self.run_ids,
            )
            self.learner.load_state({k: v.to(self.device) for k, v in state.items()}, shared,
                                    self.steps)
        return policy

    def learn(self, batch: TensorDictBase) -> None:
        """Learn from steps [R, T] this policy acted (a collector batch, or fewer steps).

        Whole decisions only: the steps before the batch's first decision step are left out
        (after a collector's probe call) and those of an unfinished decision wait for the next
        batch. Epsilon follows the run's schedule on from the saved game step.
        """
        if not self.learning or self.learner is None:
            return
        repeat = self.args.action_repeat
        batch = batch.select(*self.learner.batch_keys)
        if self._pending is None:  # the ActionRepeat call of the batch's first step
            first_call = self.policy.calls - batch.shape[1]
            batch = batch[:, (-first_call) % repeat:]
        else:
            batch = torch.cat([self._pending, batch], dim=1)
        whole = batch.shape[1] // repeat * repeat
        self._pending = batch[:, whole:] if whole < batch.shape[1] else None
        if whole == 0:
            return
        self.learner.learn(batch[:, :whole], self._step)
        self._step += whole
        a = self.args
        self.explore.eps = linear_schedule(
            a.epsilon_start, a.epsilon_end,
            a.epsilon_minutes * 60 * self.world().steps_per_second, self._step,
        )

    @torch.no_grad()
    def values_at(self, run: int, states: TensorDictBase) -> torch.Tensor:
        """Run ``run``'s action values [N, A] at N states (its Q-network's output)."""
        x = states.get(self.observation_key)
        N, R = x.shape[0], self.num_runs
        x = x.unsqueeze(1).expand(N, R, *x.shape[1:]).to(self.device)
        return self.network(x)[:, run].cpu()

