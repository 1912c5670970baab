"""Why DQN on the NRES features trails linear Q on the same features (issue 21, section 2).

Four diagnostics, each answering one question, and one figure with a panel each:

(a) **Capacity.** Can the tuned DQN arm's network (2 x 128 ReLU on the shared-OVC NRES input,
    dueling head) represent what linear Q learns? Linear Q's trained weights act (frozen,
    epsilon 0.05) for ``--fit-minutes`` on fresh worlds; the network is fitted by regression to
    linear Q's four action values on the states it visited, then acts greedily with the same
    epsilon on other fresh worlds, beside frozen linear Q and the frozen trained DQN on the same
    worlds with the same exploration draws. If the fitted network earns what linear Q earns,
    capacity is not what holds DQN back.
(b) **Value scale and TD errors.** On the same evaluation rollouts, each agent's Q(s, a) of the
    action taken against the discounted return that followed (with the agent's own gamma per
    game step): over- or under-estimation, and whether Q ranks states (correlation); and the
    logged TD errors and Q-values over 30 game minutes of the headline study (TensorBoard).
(c) **Replay.** From the trained DQN's saved replay: how often a stored transition is sampled
    as a function of when it was stored, the age of sampled transitions, the share of all
    samples drawn from the first 3 game minutes (epsilon still annealing), how many of the
    NRES features the replay holds, and how often each first-layer row is read by a minibatch
    against how often linear Q updates it. The sampling is reproduced here, not hooked inside
    ``baselines/dqn.py``: uniform over the stored decisions (torchrl's ``RandomSampler`` on the
    never-full storage), ``batch_size`` samples per gradient step, one gradient step every
    ``train_every`` game steps from ``learning_starts`` on (the schedule of the arm's params).
(d) **Learning curves** of DQN NRES (default and tuned) and linear Q from the headline study's
    run files, per game minute with 95 % intervals.

The agents come from a small study this script writes and runs when ``--agents`` holds none
(linear Q and the tuned DQN NRES arm, 4 runs x 15 game minutes on seed 11, neither a tuning nor a
report seed, agents and DQN's replay saved): about 10 CPU minutes on the 2-core machine under
load. The evaluation rollouts drive the engine directly (:class:`WaterWorldEngine`) with 8
worlds per trained run (each run's weights copied to 8 worlds): 32 worlds at once.

Run (the figures in docs/results.md, "Why DQN on the NRES features trails linear Q")::

    python benchmarks/dqn_diagnostics.py --agents /tmp/dqn-diag \\
        --headline results/neorl-vs-deep-rl --headline-dqn results/neorl-vs-deep-rl-dqn-tuned \\
        --figure docs/figures/dqn-diagnostics.png --json /tmp/dqn-diag/diagnostics.json
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from neorl_torch.threads import single_thread_libraries

# First: numba reads its pool size when it is imported (through the envs below).
single_thread_libraries()

import numpy as np  # noqa: E402
import torch  # noqa: E402

from neorl_torch.baselines.dqn_networks import QNetwork  # noqa: E402
from neorl_torch.baselines.nres_features import NRESFeatures  # noqa: E402
from neorl_torch.envs.config import WaterWorldConfig  # noqa: E402
from neorl_torch.envs.engine import WaterWorldEngine  # noqa: E402
from neorl_torch.playback import read_agents, saved_agent_class  # noqa: E402

#: The tuned DQN NRES arm of configs/neorl-vs-deep-rl.yaml (the first grid's winner).
DQN_TUNED = {"observation": "nres", "share_ovc": True, "action_repeat": 2, "dueling": True}

#: The study whose agents the diagnostics read (``--agents`` folder).
AGENTS_CONFIG = f"""\
name: dqn-diagnostics
description: >
  The agents the DQN diagnostics read: linear Q and the tuned DQN NRES arm, 4 runs x 15 game
  minutes on seed 11 (neither a tuning nor a report seed), agents and DQN's replay saved.
runs: 4
minutes: 15
seed: 11
save_agents: true
save_replay: true
env: {{}}
arms:
  - name: linear Q NRES
    kind: linear-q
  - name: DQN NRES tuned
    kind: dqn
    params: {json.dumps(DQN_TUNED)}
"""

#: Worlds per trained run in the evaluation rollouts.
WORLDS_PER_RUN = 8
EVAL_SEED, FIT_SEED, DRAW_SEED = 9001, 9002, 9003
GAMMA_LINEAR_Q, GAMMA_DQN = 0.98, 0.99  # per game step, the arms' values


# ---------------------------------------------------------------------------- the agents
def train_agents(folder: Path, nice: int) -> None:
    """Run the agents' study into ``folder`` unless its agents are there."""
    if list(folder.glob("agents/**/*.pt")):
        return
    folder.mkdir(parents=True, exist_ok=True)
    config = folder / "dqn-diagnostics.yaml"
    config.write_text(AGENTS_CONFIG)
    command = ["nice", "-n", str(nice), sys.executable, "-m", "neorl_torch.cli", "study",
               str(config), "--workers", "1", "--no-progress", "--out", str(folder)]
    print("training:", " ".join(command), flush=True)
    subprocess.run(command, check=True)


def load_agents(folder: Path) -> tuple[Any, Any, list[dict[str, Any]]]:
    """(linear Q agent, DQN agent, DQN payloads) from the study's saved agents."""
    linear = dqn = dqn_payloads = None
    for payloads in read_agents(folder / "agents"):
        kind = payloads[0]["config"]["kind"]
        agent = saved_agent_class(kind)(payloads)
        if kind == "linear-q":
            linear = agent
        elif kind == "dqn":
            dqn, dqn_payloads = agent, payloads
    if linear is None or dqn is None:
        raise SystemExit(f"{folder}/agents holds no linear Q and DQN agents")
    return linear, dqn, dqn_payloads


def replicate(net: QNetwork, copies: int, world: WaterWorldConfig, args: dict[str, Any]
              ) -> QNetwork:
    """The R runs' networks copied to R x ``copies`` runs (run r to runs r*copies ...)."""
    R = net.first.weight.shape[0]
    big = QNetwork("nres", net.first.weight.shape[2], args.get("depth", 2), world,
                   list(range(R * copies)), 0, share_ovc=True, dueling=net.dueling)
    with torch.no_grad():
        for (name, p), (_, q) in zip(net.named_parameters(), big.named_parameters(), strict=True):
            assert q.shape[0] == R * copies, name
            q.copy_(p.repeat_interleave(copies, dim=0))
    return big


def linear_q_values(W: torch.Tensor, features: NRESFeatures) -> Callable[[torch.Tensor],
                                                                         torch.Tensor]:
    """Linear Q's action values as a function: observations [..., B, D] -> [..., B, A]."""
    WT = W.transpose(1, 2)  # [B, F, A]
    runs = torch.arange(W.shape[0]).unsqueeze(-1)  # [B, 1]

    def q(obs: torch.Tensor) -> torch.Tensor:
        index, value = features.from_observation(obs)  # [..., B, n]
        return (WT[runs, index] * value.unsqueeze(-1)).sum(-2)

    return q


# ---------------------------------------------------------------------------- rollouts
def rollout(q_fn: Callable[[torch.Tensor], torch.Tensor], world: WaterWorldConfig,
            num_worlds: int, seed: int, minutes: float, action_repeat: int, epsilon: float
            ) -> dict[str, np.ndarray]:
    """Act epsilon-greedily on Q for ``minutes`` in ``num_worlds`` fresh worlds.

    A decision every ``action_repeat`` game steps, held in between; exploration draws from one
    generator (``DRAW_SEED``), so every policy run with the same repeat gets the same draws.

    Returns:
        dict: ``obs`` [T, B, 4 + 5C] (each step's state), ``action`` [T, B], ``reward`` [T, B],
        ``q`` [T, B, A] (the values at each decision step, repeated while held), ``decision``
        [T] bool.
    """
    engine = WaterWorldEngine(world, num_worlds, seed=seed, world_ids=list(range(num_worlds)))
    engine.reset()
    T = round(minutes * 60 * world.steps_per_second)
    generator = torch.Generator().manual_seed(DRAW_SEED)
    obs = np.empty((T, num_worlds, world.observation_size), dtype=np.float32)
    actions = np.empty((T, num_worlds), dtype=np.int64)
    rewards = np.empty((T, num_worlds), dtype=np.float32)
    q_all = np.empty((T, num_worlds, 4), dtype=np.float32)
    action = q = None
    with torch.no_grad():
        for t in range(T):
            obs[t] = engine.observation()
            if t % action_repeat == 0:
                q = q_fn(torch.from_numpy(obs[t]))  # [B, A]
                explore = torch.rand(num_worlds, generator=generator) < epsilon
                random_action = torch.randint(0, 4, (num_worlds,), generator=generator)
                action = torch.where(explore, random_action, q.argmax(-1)).numpy()
            q_all[t], actions[t] = q.numpy(), action
            rewards[t] = engine.step(action).reward
    decision = np.arange(T) % action_repeat == 0
    return {"obs": obs, "action": actions, "reward": rewards, "q": q_all, "decision": decision}


def discounted_returns(reward: np.ndarray, gamma: float) -> np.ndarray:
    """G_t = sum_k gamma^k r_{t+k} over the rollout [T, B] (truncated at its end)."""
    G = np.zeros_like(reward, dtype=np.float64)
    running = np.zeros(reward.shape[1])
    for t in range(reward.shape[0] - 1, -1, -1):
        running = reward[t] + gamma * running
        G[t] = running
    return G


def value_check(roll: dict[str, np.ndarray], gamma: float, action_repeat: int,
                tail_steps: int = 1500) -> dict[str, float]:
    """Q(s, a) of the actions taken against the return that followed; one-step TD errors.

    Decision steps only, without the last ``tail_steps`` (where the truncated return is short).
    The TD error of a decision is ``r_d + gamma^repeat max_b Q(s', b) - Q(s, a)`` with ``r_d``
    the decision's discounted reward (the online values stand in for DQN's target network).
    """
    T = roll["reward"].shape[0]
    G = discounted_returns(roll["reward"], gamma)
    steps = np.flatnonzero(roll["decision"][: T - min(tail_steps, T // 3)])
    chosen = np.take_along_axis(roll["q"][steps], roll["action"][steps][..., None], -1)[..., 0]
    ret = G[steps]
    discounts = gamma ** np.arange(action_repeat)
    r_d = sum(discounts[k] * roll["reward"][steps + k] for k in range(action_repeat))
    next_max = roll["q"][steps + action_repeat].max(-1)
    td = r_d + gamma**action_repeat * next_max - chosen
    return {
        "mean_q_taken": float(chosen.mean()),
        "mean_return": float(ret.mean()),
        "q_over_return": float(chosen.mean() / ret.mean()),
        "correlation_q_return": float(np.corrcoef(chosen.ravel(), ret.ravel())[0, 1]),
        "mean_abs_td": float(np.abs(td).mean()),
        "abs_td_over_q": float(np.abs(td).mean() / np.abs(chosen).mean()),
    }


def rate_per_run(roll: dict[str, np.ndarray], world: WaterWorldConfig, runs: int
                 ) -> np.ndarray:
    """Reward per game second of each trained run (the mean over its worlds), [runs]."""
    seconds = roll["reward"].shape[0] / world.steps_per_second
    per_world = roll["reward"].sum(0) / seconds
    return per_world.reshape(runs, -1).mean(1)


def interval(values: np.ndarray) -> tuple[float, float]:
    """Mean and 95 % Student-t half-width."""
    from scipy import stats

    values = np.asarray(values, dtype=np.float64)
    half = stats.t.ppf(0.975, len(values) - 1) * values.std(ddof=1) / math.sqrt(len(values))
    return float(values.mean()), float(half)


# ---------------------------------------------------------------------------- (a) capacity
def fit_to_linear_q(obs: torch.Tensor, target: torch.Tensor, world: WaterWorldConfig,
                    steps: int, seed: int = 0) -> tuple[QNetwork, dict[str, float]]:
    """The tuned arm's network [R runs] fitted by MSE regression to linear Q's action values.

    Args:
        obs (Tensor, [N, R, D]): states run r's linear Q visited.
        target (Tensor, [N, R, A]): linear Q's action values there.
        steps (int): Adam steps (lr 1e-3, 512 states per run a step).

    Returns:
        (network, figures): R^2 of the values and of the advantages (Q - mean_a Q) and the
        share of states where the fitted greedy action is linear Q's, on the held-out fifth.
    """
    N, R, _ = obs.shape
    held_out = N // 5
    train_obs, test_obs = obs[held_out:], obs[:held_out]
    train_q, test_q = target[held_out:], target[:held_out]
    net = QNetwork("nres", 128, 2, world, list(range(R)), seed, share_ovc=True, dueling=True)
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-3)
    generator = torch.Generator().manual_seed(seed)
    for step in range(steps):
        rows = torch.randint(0, N - held_out, (512,), generator=generator)
        loss = torch.nn.functional.mse_loss(net(train_obs[rows]), train_q[rows])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        if step == steps // 2:
            for group in optimizer.param_groups:
                group["lr"] = 3e-4
    with torch.no_grad():
        pred = net(test_obs)

    def r2(p: torch.Tensor, y: torch.Tensor) -> float:
        return float(1 - ((p - y) ** 2).sum() / ((y - y.mean()) ** 2).sum())

    advantage = lambda q: q - q.mean(-1, keepdim=True)  # noqa: E731
    figures = {
        "r2_values": r2(pred, test_q),
        "r2_advantages": r2(advantage(pred), advantage(test_q)),
        "greedy_agreement": float((pred.argmax(-1) == test_q.argmax(-1)).float().mean()),
        "fit_states_per_run": N,
    }
    return net, figures


def active_units(net: QNetwork, obs: torch.Tensor) -> float:
    """Share of the first hidden layer's units active (> 0) on at least one of the states."""
    with torch.no_grad():
        h = torch.relu(net.first(*net.input.sparse(obs)))  # [N, R, H]
    return float((h > 0).any(0).float().mean())


# ---------------------------------------------------------------------------- (c) replay
def replay_statistics(payloads: list[dict[str, Any]], world: WaterWorldConfig,
                      params: dict[str, Any]) -> dict[str, Any]:
    """Sampling ages, reads per stored transition and per first-layer row, feature coverage.

    The replay holds every decision (100,000 per run, never full in 15 minutes), oldest first,
    so item i was stored at decision i. Gradient step g runs at game step ``learning_starts +
    g train_every`` with ``k_g`` = (that step) / ``action_repeat`` decisions stored and draws
    ``batch_size`` of them uniformly: item i is read ``batch_size / k_g`` times in expectation
    at each step with ``k_g > i``.
    """
    repeat = params.get("action_repeat", 5)
    batch = params.get("batch_size", 64)
    every = params.get("train_every", 4)
    starts = params.get("learning_starts", 1000)
    features = NRESFeatures(world, share_ovc=True)
    per_minute = 60 * world.steps_per_second / repeat  # decisions per game minute
    out: dict[str, Any] = {"runs": []}
    reads_by_minute = []
    for payload in payloads:
        states = payload["state"]["replay.state"]  # [n, D]
        n = states.shape[0]
        steps_g = np.arange(starts, n * repeat + 1, every)
        k = steps_g // repeat  # decisions stored at each gradient step
        # expected reads of item i: sum over g with k_g > i of batch / k_g
        inverse = np.zeros(n + 1)
        np.add.at(inverse, k, batch / k)
        reads = np.cumsum(inverse[::-1])[::-1][1:]  # reads[i] = sum_{k_g >= i + 1} batch / k_g
        index, _ = features.from_observation(states)  # [n, 24]
        visits = np.bincount(index.reshape(-1).numpy(), minlength=features.num_features)
        row_reads = np.bincount(index.reshape(-1).numpy(),
                                weights=np.repeat(reads, index.shape[1]),
                                minlength=features.num_features)
        visited = visits > 0
        early = int(3 * per_minute)
        late = steps_g >= steps_g[-1] - 5 * 60 * world.steps_per_second  # the last 5 minutes
        minute_of = (np.arange(n) // per_minute).astype(int)
        reads_by_minute.append(np.bincount(minute_of, weights=reads) / np.bincount(minute_of))
        # mean age over all samples of the run: each step's samples are uniform on [0, k_g)
        mean_age = float((k / 2).mean() / per_minute)
        # a replay of 5,000 decisions (the stage-2 setting): features its last window holds
        window = np.bincount(index[-5000:].reshape(-1).numpy(), minlength=features.num_features)
        out["runs"].append({
            "decisions": int(n),
            "features_visited": int(visited.sum()),
            "features_in_last_5000": int((window > 0).sum()),
            "share_of_samples_from_first_3_min": float(reads[:early].sum() / reads.sum()),
            "share_of_last_5_min_samples_from_first_3_min": float(
                (np.minimum(early, k[late]) / k[late]).mean()),
            "mean_reads_per_transition": float(reads.mean()),
            "reads_first_minute_transition": float(reads[: int(per_minute)].mean()),
            "reads_last_minute_transition": float(reads[-int(per_minute):].mean()),
            "mean_sample_age_minutes": mean_age,
            "mean_sample_age_at_end_minutes": float(k[-1] / 2 / per_minute),
            "median_row_reads_per_visit": float(np.median(row_reads[visited] / visits[visited])),
            "median_row_reads": float(np.median(row_reads[visited])),
            "median_row_visits_decisions": float(np.median(visits[visited])),
        })
    keys = out["runs"][0].keys()
    out["mean"] = {key: float(np.mean([r[key] for r in out["runs"]])) for key in keys}
    out["reads_by_minute"] = np.mean(reads_by_minute, axis=0).tolist()
    return out


# ---------------------------------------------------------------------------- (b), (d) logs
def learning_curve(folder: Path, arm: str, minutes: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean R/s per game minute over the arm's runs and its 95 % half-width, [minutes] each."""
    from scipy import stats

    per_run = []
    for f in sorted((folder / "runs" / arm).glob("run_*.npz")):
        with np.load(f, allow_pickle=False) as data:
            rewards = data["rewards"].astype(np.float64)  # per 0.2 s bin
        bins = len(rewards) // minutes
        per_run.append(rewards[: bins * minutes].reshape(minutes, bins).sum(1) / 60)
    per_run = np.array(per_run)
    half = stats.t.ppf(0.975, len(per_run) - 1) * per_run.std(0, ddof=1) / math.sqrt(len(per_run))
    return per_run.mean(0), half


def tb_means(folder: Path, arm: str, tags: list[str]
             ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per tag, (game seconds, mean over runs) of TensorBoard scalars of an arm's runs."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    series: dict[str, list[dict[int, float]]] = {tag: [] for tag in tags}
    for run in sorted((folder / "tb" / arm).glob("run_*")):
        events = EventAccumulator(str(run), size_guidance={"scalars": 0, "tensors": 1,
                                                           "histograms": 1, "images": 1})
        events.Reload()
        for tag in tags:
            series[tag].append({e.step: e.value for e in events.Scalars(tag)})
    out = {}
    for tag, runs in series.items():
        steps = sorted(set.intersection(*(set(s) for s in runs)))
        out[tag] = (np.array(steps), np.array([[s[t] for t in steps] for s in runs]).mean(0))
    return out


# ---------------------------------------------------------------------------- the figure
#: One colour per agent in every panel.
COLOURS = {"linear Q": "C0", "DQN default": "C1", "DQN tuned": "C2"}
EXTRA_COLOURS = ["C3", "C4", "C5", "C6"]  # curves added with --add-curve


def draw(figure: Path, data: dict[str, Any]) -> None:
    """Six panels from ``data`` (the JSON's ``figure_data``): (d) curves, (b) Q scale and TD
    errors over game time, (a) capacity, (b) Q against return, (c) replay reads."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 3, figsize=(16, 9))
    a = ax[0, 0]
    extra = iter(EXTRA_COLOURS)
    for name, curve in data["curves"].items():
        mean, half = np.array(curve["mean"]), np.array(curve["half95"])
        minutes = np.arange(len(mean)) + 0.5
        colour = COLOURS.get(name) or next(extra)
        a.plot(minutes, mean, label=curve["label"], color=colour)
        a.fill_between(minutes, mean - half, mean + half, alpha=0.2, color=colour)
    a.set(title="(d) learning curves, report seed 4711, 20 runs", xlabel="game minute",
          ylabel="R/s (95 % interval)")
    a.legend(fontsize=8)

    a = ax[0, 1]
    for name, series in data["logs"].items():
        a.plot(np.array(series["q_s"]) / 60, series["q"], color=COLOURS[name],
               label=f"{name}: logged Q")
        a.plot(np.array(series["rate_s"]) / 60, series["implied"], "--", color=COLOURS[name],
               label=f"{name}: reward rate per step / (1 - gamma)")
    a.set(title="(b) Q-values over game time (headline logs, 20 runs)", xlabel="game minute",
          ylabel="Q")
    a.legend(fontsize=7)

    a = ax[0, 2]
    for name, series in data["logs"].items():
        a.plot(np.array(series["td_s"]) / 60, series["td"], color=COLOURS[name], label=name)
    a.set(title="(b) logged |TD error| over game time", xlabel="game minute",
          ylabel="|TD error|")
    a.legend(fontsize=8)

    a = ax[1, 0]
    names = list(data["capacity"])
    a.bar(range(len(names)), [data["capacity"][n]["mean"] for n in names],
          yerr=[data["capacity"][n]["half95"] for n in names], capsize=4,
          color=[COLOURS["linear Q"] if "linear" in n else COLOURS["DQN tuned"] for n in names],
          alpha=0.9)
    a.set_xticks(range(len(names)), names, rotation=20, ha="right", fontsize=8)
    a.set(title="(a) capacity: frozen policies on the same fresh worlds, epsilon 0.05",
          ylabel="R/s (4 runs x 8 worlds, 95 % interval)")

    a = ax[1, 1]
    top = 0.0
    for name, (q, g) in data["values_binned"].items():
        colour = COLOURS["linear Q"] if "linear" in name else COLOURS["DQN tuned"]
        a.plot(g, q, "o-", label=name, markersize=3, color=colour)
        top = max(top, max(q), max(g))
    a.plot([0, top], [0, top], "k:", label="Q = return")
    a.set(title="(b) Q(s, a) against the discounted return that followed",
          xlabel="return (mean in 12 bins of Q)", ylabel="Q(s, a)")
    a.legend(fontsize=8)

    a = ax[1, 2]
    reads = np.array(data["reads_by_minute"])
    a.bar(np.arange(len(reads)) + 0.5, reads, width=0.9, color=COLOURS["DQN tuned"])
    a.set(title="(c) DQN replay: samples of a transition, by when stored",
          xlabel="game minute stored", ylabel="expected samples over the 15-minute run")
    fig.tight_layout()
    figure.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(figure, dpi=100)
    print(f"wrote {figure}")


def binned(q: np.ndarray, g: np.ndarray, bins: int = 12) -> tuple[list[float], list[float]]:
    """Mean Q and mean return in bins of Q (quantiles)."""
    edges = np.quantile(q, np.linspace(0, 1, bins + 1))
    which = np.clip(np.searchsorted(edges, q, side="right") - 1, 0, bins - 1)
    return ([float(q[which == b].mean()) for b in range(bins)],
            [float(g[which == b].mean()) for b in range(bins)])


# ---------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=Path,
                        help="folder of the agents' study (run here when it has no agents)")
    parser.add_argument("--headline", type=Path,
                        help="the neorl-vs-deep-rl study folder (linear Q, DQN NRES)")
    parser.add_argument("--headline-dqn", type=Path,
                        help="the study folder of the tuned DQN NRES arm on the report seed")
    parser.add_argument("--figure", type=Path, default=Path("docs/figures/dqn-diagnostics.png"))
    parser.add_argument("--json", type=Path, default=None, help="write the figures here")
    parser.add_argument("--fit-minutes", type=float, default=2.0,
                        help="game minutes of linear Q's rollout the network is fitted on")
    parser.add_argument("--eval-minutes", type=float, default=3.0,
                        help="game minutes of each evaluation rollout")
    parser.add_argument("--fit-steps", type=int, default=6000, help="Adam steps of the fit")
    parser.add_argument("--nice", type=int, default=3, help="nice level of the agents' study")
    parser.add_argument("--redraw", type=Path, default=None,
                        help="only redraw the figure from this script's earlier --json output")
    parser.add_argument("--add-curve", nargs=3, action="append", default=[],
                        metavar=("LABEL", "FOLDER", "ARM"),
                        help="also draw this arm's learning curve in panel (d): a label, a study "
                             "folder on the report seed and the arm's folder name under runs/")
    args = parser.parse_args(argv)
    if args.redraw is not None:
        result = json.loads(args.redraw.read_text())
        for label, folder, arm in args.add_curve:
            mean, half = learning_curve(Path(folder), arm, 30)
            result["figure_data"]["curves"][label] = {
                "label": label, "mean": mean.round(4).tolist(), "half95": half.round(4).tolist()}
        draw(args.figure, result["figure_data"])
        return result
    if None in (args.agents, args.headline, args.headline_dqn):
        parser.error("--agents, --headline and --headline-dqn are needed (or --redraw)")
    torch.set_num_threads(1)
    torch.manual_seed(0)
    started = time.time()

    train_agents(args.agents, args.nice)
    linear, dqn, dqn_payloads = load_agents(args.agents)
    world = linear.world()
    R, B = linear.num_runs, linear.num_runs * WORLDS_PER_RUN
    features = NRESFeatures(world, share_ovc=True)
    W_big = linear.policy.W.repeat_interleave(WORLDS_PER_RUN, dim=0)  # [B, A, F]
    linear_fn = linear_q_values(W_big, features)
    dqn_params = dqn.config["params"]
    dqn_big = replicate(dqn.network, WORLDS_PER_RUN, world, dqn_params)
    epsilon = 0.05
    result: dict[str, Any] = {"epsilon": epsilon, "runs": R, "worlds": B}

    # (a) linear Q's states and values, the fit, then every policy on the same fresh worlds
    fit_roll = rollout(linear_fn, world, B, FIT_SEED, args.fit_minutes, 1, epsilon)
    obs = torch.from_numpy(fit_roll["obs"])  # [T, B, D]: run r's worlds are r*8 ... r*8+7
    T = obs.shape[0]
    obs_runs = obs.view(T, R, WORLDS_PER_RUN, -1).transpose(1, 2).reshape(T * WORLDS_PER_RUN,
                                                                          R, -1)
    target = torch.from_numpy(fit_roll["q"]).view(T, R, WORLDS_PER_RUN, -1)
    target = target.transpose(1, 2).reshape(T * WORLDS_PER_RUN, R, -1)
    perm = torch.randperm(obs_runs.shape[0], generator=torch.Generator().manual_seed(1))
    fitted, fit = fit_to_linear_q(obs_runs[perm], target[perm], world, args.fit_steps)
    result["fit"] = fit
    print("fit:", json.dumps(fit), flush=True)
    fitted_big = replicate(fitted, WORLDS_PER_RUN, world, {"depth": 2})

    policies = {
        "linear Q (frozen)": (linear_fn, 1, GAMMA_LINEAR_Q),
        "net fitted to linear Q, repeat 1": (fitted_big, 1, GAMMA_LINEAR_Q),
        "net fitted to linear Q, repeat 2": (fitted_big, 2, GAMMA_LINEAR_Q),
        "trained DQN (frozen), repeat 2": (dqn_big, 2, GAMMA_DQN),
        "trained DQN (frozen), repeat 1": (dqn_big, 1, GAMMA_DQN),
    }
    capacity, checks, rolls = {}, {}, {}
    for name, (fn, repeat, gamma) in policies.items():
        roll = rollout(fn, world, B, EVAL_SEED, args.eval_minutes, repeat, epsilon)
        rates = rate_per_run(roll, world, R)
        capacity[name] = interval(rates)
        checks[name] = value_check(roll, gamma, repeat)
        rolls[name] = roll
        print(f"{name}: {capacity[name][0]:.3f} +- {capacity[name][1]:.3f} R/s; "
              f"{json.dumps(checks[name])}", flush=True)
    result["capacity"] = {k: {"mean": m, "half95": h} for k, (m, h) in capacity.items()}
    result["value_checks"] = checks

    binned_values = {}
    for name, gamma in (("linear Q (frozen)", GAMMA_LINEAR_Q),
                        ("trained DQN (frozen), repeat 2", GAMMA_DQN)):
        roll = rolls[name]
        G = discounted_returns(roll["reward"], gamma)
        steps = np.flatnonzero(roll["decision"][: -min(1500, len(roll["decision"]) // 3)])
        chosen = np.take_along_axis(roll["q"][steps], roll["action"][steps][..., None], -1)
        binned_values[name] = binned(chosen.ravel(), G[steps].ravel())
    eval_obs = torch.from_numpy(rolls["trained DQN (frozen), repeat 2"]["obs"][::10])
    result["active_first_layer_units"] = {
        "trained DQN": active_units(dqn_big, eval_obs),
        "fitted to linear Q": active_units(fitted_big, eval_obs),
        "at initialisation": active_units(
            QNetwork("nres", 128, 2, world, list(range(B)), 5, share_ovc=True, dueling=True),
            eval_obs),
    }
    print("active units:", json.dumps(result["active_first_layer_units"]), flush=True)

    # (c) replay
    replay = replay_statistics(dqn_payloads, world, {**DQN_TUNED, **dqn_params})
    result["replay"] = replay["mean"]
    print("replay:", json.dumps(replay["mean"]), flush=True)

    # (b), (d) from the headline studies' logs
    curves = {}
    for name, label, folder, arm in (
            ("linear Q", "linear Q NRES", args.headline, "linear-Q-NRES"),
            ("DQN default", "DQN NRES (shared OVC block)", args.headline, "DQN-NRES"),
            ("DQN tuned", "DQN NRES tuned (grid winner)", args.headline_dqn, "DQN-NRES-tuned")):
        mean, half = learning_curve(folder, arm, 30)
        curves[name] = {"label": label, "mean": mean.round(4).tolist(),
                        "half95": half.round(4).tolist()}
    logs = {}
    sps = world.steps_per_second
    for name, folder, arm, gamma in (("linear Q", args.headline, "linear-Q-NRES", GAMMA_LINEAR_Q),
                                     ("DQN tuned", args.headline_dqn, "DQN-NRES-tuned",
                                      GAMMA_DQN)):
        scalars = tb_means(folder, arm, ["charts/learner_reward_per_s", "losses/q_values",
                                         "losses/abs_td_error"])
        rate_s, rate = scalars["charts/learner_reward_per_s"]
        q_s, q = scalars["losses/q_values"]
        td_s, td = scalars["losses/abs_td_error"]
        logs[name] = {"q_s": q_s.tolist(), "q": q.round(4).tolist(), "td_s": td_s.tolist(),
                      "td": td.round(5).tolist(), "rate_s": rate_s.tolist(),
                      "implied": (rate / sps / (1 - gamma)).round(4).tolist()}
        result.setdefault("logged", {})[name] = {
            f"q_at_{m}min": float(q[np.searchsorted(q_s, m * 60)]) for m in (5, 15, 30)
            if m * 60 <= q_s[-1]}
        result["logged"][name].update({
            f"implied_at_{m}min": float(rate[np.searchsorted(rate_s, m * 60)])
            / sps / (1 - gamma) for m in (5, 15, 29)})
    result["values_binned"] = binned_values
    result["figure_data"] = {"curves": curves, "logs": logs, "capacity": result["capacity"],
                             "values_binned": binned_values,
                             "reads_by_minute": replay["reads_by_minute"]}
    draw(args.figure, result["figure_data"])
    result["seconds"] = time.time() - started
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1))
    print(f"done in {result['seconds']:.0f} s")
    return result


if __name__ == "__main__":
    main()
