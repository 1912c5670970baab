"""The Gymnasium state-space study: neoRL, linear Q and DQN on the same tiles, then a new goal.

``python -m neorl_torch.gymnav --env mountain-car --runs 10 --episodes 50 --seed 11 --out DIR``

For every arm, R runs (batched) learn for E episodes of the env's own task; then the goal
switches to the task's second region (Mountain Car: the left hill) for S more episodes, without
resetting anything: neoRL gets the new region as its desire, the reward-driven arms get the new
goal's reward (0 on reaching it, -1 per step otherwise). It prints a table and writes
``DIR/table.md``, ``DIR/episodes.json`` (steps and outcomes of every episode of every run) and
``DIR/steps.png`` (mean steps per episode with a 95 % band over runs).

Measures (docs/gymnasium.md): **episodes to solve**: the first episode e at which the mean
steps of episodes e-9 .. e is at most ``--solve-steps`` (default: the task's); **steps per
episode** over windows of episodes; after the switch, the steps of the first episode and the
share of episodes that reached the new goal. Intervals are 95 % Student-t over runs.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from neorl_torch.threads import single_thread_libraries

#: Arms and the options each takes (``--neorl alpha=0.5,coupling=all-maps``).
ARM_NAMES = ("neorl", "linear-q", "dqn")
NEORL_OPTIONS = ("alpha", "gamma", "epsilon", "coupling", "step_size", "exploration_bonus",
                 "initial_value", "learn_every")
LINEAR_Q_OPTIONS = ("alpha", "gamma", "epsilon")
#: The settings chosen on tuning seed 1 (docs/gymnasium.md), per task.
TUNED = {
    "neorl": {"coupling": "all-maps", "alpha": 0.5, "step_size": "count", "initial_value": 1.0,
              "learn_every": 10},
    "linear-q": {"alpha": 0.5, "gamma": 1.0, "epsilon": 0.0},
    "dqn": {},
}
#: The window of episodes whose mean must reach ``--solve-steps``.
SOLVE_WINDOW = 10
#: The default ``--solve-steps`` per task: Mountain Car's own limit (MountainCar-v0 ends an
#: episode at 200 steps), and the same for Acrobot.
SOLVE_STEPS = {"mountain-car": 200, "acrobot": 200}


def parse_options(text: str, allowed: tuple[str, ...], flag: str) -> dict:
    """``"alpha=0.5,coupling=all-maps"`` -> ``{"alpha": 0.5, "coupling": "all-maps"}``."""
    options: dict = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        key, sep, value = item.partition("=")
        if not sep or key not in allowed:
            raise ValueError(f"{flag}: {item!r} is not key=value with a key of {list(allowed)}")
        try:
            number = float(value)
            options[key] = int(number) if number.is_integer() and "." not in value \
                and "e" not in value.lower() else number
        except ValueError:
            options[key] = value
    return options


def episodes_to_solve(steps, solve_steps: float, window: int = SOLVE_WINDOW):
    """Per run, the first episode (1-based) whose trailing ``window`` mean is <= solve_steps.

    Returns:
        ndarray [R] float: the episode, NaN where no window qualifies.
    """
    import numpy as np

    steps = np.asarray(steps, dtype=np.float64)
    R, E = steps.shape
    out = np.full(R, np.nan)
    if E < window:
        return out
    kernel = np.ones(window) / window
    for r in range(R):
        means = np.convolve(steps[r], kernel, mode="valid")  # means[i]: episodes i .. i+w-1
        hit = np.flatnonzero(means <= solve_steps)
        if hit.size:
            out[r] = hit[0] + window
    return out


def _interval(values) -> str:
    import numpy as np

    from neorl_torch.train.metrics import mean_interval

    values = np.asarray(values, dtype=np.float64)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return "-"
    mean, half = mean_interval(values)
    return f"{mean:.0f}" if not np.isfinite(half) else f"{mean:.0f} ± {half:.0f}"


def summarise(name: str, learned, switched, solve_steps: float) -> dict:
    """One table row: episodes to solve, steps per episode windows, the switch's outcome."""
    import numpy as np

    steps = learned.steps
    E = steps.shape[1]
    solve = episodes_to_solve(steps, solve_steps)
    row = {
        "arm": name,
        "solved": f"{int(np.isfinite(solve).sum())}/{len(solve)}",
        "episodes to solve": _interval(solve),
        "steps, episodes 1-10": _interval(steps[:, :10].mean(axis=1)),
        f"steps, episodes {max(1, E - 9)}-{E}": _interval(steps[:, -10:].mean(axis=1)),
    }
    if switched is not None:
        row["new goal: steps, 1st episode"] = _interval(switched.steps[:, 0])
        row[f"new goal: steps, episodes 1-{switched.steps.shape[1]}"] = _interval(
            switched.steps.mean(axis=1))
        row["new goal reached"] = f"{switched.reached.mean():.0%}"
    return row


def markdown_table(rows: list[dict]) -> str:
    """Rows of equal keys as a markdown table."""
    head = list(rows[0])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(str(r[h]) for h in head) + " |" for r in rows]
    return "\n".join(lines)


def plot(results: dict, path: Path, title: str) -> None:
    """Mean steps per episode with 95 % bands, learning then the new goal."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from neorl_torch.train.metrics import mean_interval

    fig, ax = plt.subplots(figsize=(7, 4))
    for name, phases in results.items():
        steps = np.concatenate([np.asarray(p["steps"]) for p in phases], axis=1)
        mean, half = mean_interval(steps.astype(np.float64))
        x = np.arange(1, steps.shape[1] + 1)
        line, = ax.plot(x, mean, label=name)
        if np.isfinite(half).all():
            ax.fill_between(x, mean - half, mean + half, alpha=0.2, color=line.get_color())
    first = next(iter(results.values()))
    if len(first) > 1:
        ax.axvline(len(first[0]["steps"][0]) + 0.5, color="grey", ls="--", lw=1)
        ax.text(len(first[0]["steps"][0]) + 1, ax.get_ylim()[1] * 0.9, "new goal", color="grey")
    ax.set_yscale("log")
    ax.set_xlabel("episode")
    ax.set_ylabel("steps per episode (mean over runs, 95 % band)")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def build_parser() -> argparse.ArgumentParser:
    """The command's options."""
    p = argparse.ArgumentParser(prog="python -m neorl_torch.gymnav", description=__doc__.split(
        "\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="mountain-car",
                   help="a named task (mountain-car, acrobot) or any Gymnasium id")
    p.add_argument("--runs", type=int, default=10, help="runs per arm (R, batched)")
    p.add_argument("--episodes", type=int, default=50, help="episodes of the env's own goal")
    p.add_argument("--switch-episodes", type=int, default=5,
                   help="episodes with the second goal afterwards (0: no switch)")
    p.add_argument("--seed", type=int, default=11, help="the study's seed (tuning used 1)")
    p.add_argument("--arms", default=",".join(ARM_NAMES), help="which arms, comma-separated")
    p.add_argument("--resolutions", default="2,3,5,7,11,13", help="tile map resolutions")
    p.add_argument("--velocity-tiles", type=int, default=None,
                   help="V x V tiles of the task's velocity dims crossed with the tiles")
    p.add_argument("--max-episode-steps", type=int, default=None,
                   help="episode limit (default: the task's)")
    p.add_argument("--solve-steps", type=float, default=None,
                   help="solved once the mean of 10 episodes is at most this (default: task's)")
    p.add_argument("--neorl", default="", help="neoRL options, key=value,... over the tuned")
    p.add_argument("--linear-q", default="", help="linear Q options, key=value,...")
    p.add_argument("--dqn", default="", help="DQN options (DQNOptions fields), key=value,...")
    p.add_argument("--out", type=Path, required=True, help="folder for the table and figure")
    return p


def _check_args(args: argparse.Namespace) -> None:
    for flag in ("runs", "episodes"):
        value = getattr(args, flag)
        if value < 1:
            raise ValueError(f"--{flag} must be >= 1, got {value}")
    if args.switch_episodes < 0:
        raise ValueError(f"--switch-episodes must be >= 0, got {args.switch_episodes}")
    if args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    arms = [a.strip() for a in args.arms.split(",") if a.strip()]
    unknown = [a for a in arms if a not in ARM_NAMES]
    if not arms or unknown:
        raise ValueError(f"--arms: {unknown or arms} not among {list(ARM_NAMES)}")
    args.arm_list = arms
    try:
        args.resolution_list = tuple(int(n) for n in args.resolutions.split(","))
    except ValueError:
        raise ValueError(f"--resolutions must be integers like 2,3,5, got "
                         f"{args.resolutions!r}") from None


def run(args: argparse.Namespace) -> list[dict]:
    """Run the study; returns the table's rows."""
    from neorl_torch.gymnav.envs import task_for
    from neorl_torch.gymnav.learners import (
        DQNLearner,
        DQNOptions,
        LinearQLearner,
        NeoRLLearner,
    )
    from neorl_torch.gymnav.loop import EpisodeLoop
    from neorl_torch.nres.box import BoxModality, bounds_of, in_region

    task = task_for(args.env)
    solve_steps = args.solve_steps or SOLVE_STEPS.get(args.env, 200)
    options = {
        "neorl": {**TUNED["neorl"], **parse_options(args.neorl, NEORL_OPTIONS, "--neorl")},
        "linear-q": {**TUNED["linear-q"],
                     **parse_options(args.linear_q, LINEAR_Q_OPTIONS, "--linear-q")},
        "dqn": parse_options(args.dqn, tuple(DQNOptions.__dataclass_fields__), "--dqn"),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    results, rows = {}, []
    for arm in args.arm_list:
        start = time.time()
        loop = EpisodeLoop(task, args.runs, args.seed, args.max_episode_steps)
        space = loop.observation_space
        dims = [list(task.names).index(d) for d in task.dims]
        lo, hi = bounds_of(space.low, space.high, dims, names=task.names)
        velocity = {}
        if args.velocity_tiles and task.velocity_dims:
            velocity = {"velocity_dims": task.velocity_dims,
                        "velocity_bounds": task.velocity_bounds,
                        "velocity_tiles": args.velocity_tiles}
        modality = BoxModality(len(task.names), task.dims, (lo, hi), region=task.goal or None,
                               names=task.names, resolutions=args.resolution_list, **velocity)
        A = loop.num_actions
        if arm == "neorl":
            if not task.goal:
                raise ValueError(f"--env {args.env}: neoRL needs a goal region; the named "
                                 f"tasks have one")
            learner = NeoRLLearner(modality, args.runs, A, args.seed, **options["neorl"])
        elif arm == "linear-q":
            learner = LinearQLearner(modality, args.runs, A, args.seed, **options["linear-q"])
        else:
            learner = DQNLearner(modality, args.runs, A, args.seed,
                                 DQNOptions(**options["dqn"]))
        learned = loop.run(learner, args.episodes)
        switched = None
        if args.switch_episodes and task.switch_goal:
            learner.restart_draws("switch")
            if arm == "neorl":
                learner.set_region(task.switch_goal)
            switched = loop.run(learner, args.switch_episodes,
                                goal=lambda obs: in_region(obs, task.names, task.switch_goal))
        loop.close()
        phases = [learned] + ([switched] if switched is not None else [])
        results[learner.name] = [
            {"steps": p.steps.tolist(), "reached": p.reached.tolist()} for p in phases
        ]
        rows.append(summarise(learner.name, learned, switched, solve_steps))
        print(f"{learner.name}: {time.time() - start:.0f} s wall", file=sys.stderr, flush=True)
        # Written after every arm, so a long study keeps what it has finished.
        table = markdown_table(rows)
        settings = {"env": args.env, "runs": args.runs, "episodes": args.episodes,
                    "switch_episodes": args.switch_episodes, "seed": args.seed,
                    "resolutions": list(args.resolution_list),
                    "velocity_tiles": args.velocity_tiles, "solve_steps": solve_steps,
                    "options": {a: options[a] for a in args.arm_list},
                    "goal": task.goal, "switch_goal": task.switch_goal}
        (args.out / "table.md").write_text(table + "\n")
        (args.out / "episodes.json").write_text(json.dumps({"settings": settings,
                                                            "arms": results}) + "\n")
    plot(results, args.out / "steps.png", f"{task.env_id}, seed {args.seed}, {args.runs} runs")
    print(table)
    return rows


def main(argv: list[str] | None = None) -> int:
    """Entry point; bad options exit 2 with the message, no traceback."""
    if "numba" not in sys.modules:  # its pool is sized once, at import; a caller's stays as is
        single_thread_libraries()
    args = build_parser().parse_args(argv)
    try:
        _check_args(args)
        import torch

        torch.set_num_threads(1)
        run(args)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    return 0
