"""The ``neorl-torch`` command line: train, study, plot, compare, eval, watch.

Examples:
    neorl-torch train --config configs/pc-ovc.yaml
    neorl-torch study configs/quickstart.yaml
    neorl-torch study quickstart          (a config shipped with the package, by name)
    neorl-torch study configs/quickstart.yaml --backend ray --address HEAD:6379
    neorl-torch plot results/quickstart
    neorl-torch plot results/compositionality --window 10-15 --window 25-30
    neorl-torch compare results/quickstart results/quickstart-dqn --window 8-10 --out cmp
    neorl-torch eval results/quickstart/agents --minutes 2 --desire -1 1 --no-learning
    neorl-torch watch results/quickstart/agents/neoRL-PC-OVC --run 0 --out run0.mp4
"""

from __future__ import annotations

import argparse
import errno
import io
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

from neorl_torch import __version__
from neorl_torch.compiled import ENVIRONMENT_VARIABLE, IMPLEMENTATIONS

_DEVICE_HELP = "torch device of DQN and of neoRL's torch backend (default cpu), e.g. cuda"
_IMPLEMENTATION_HELP = (
    f"compiled: numba twins where the setup has them (the default); reference: the torch, "
    f"torchrl and pymunk code only, the same results, slower (sets {ENVIRONMENT_VARIABLE})"
)


def _train(args: argparse.Namespace) -> int:
    from neorl_torch.config import ConfigError, read_yaml, require_device
    from neorl_torch.files import write_atomically
    from neorl_torch.train.config import load_train_config
    from neorl_torch.train.metrics import BIN_SECONDS, summarize
    from neorl_torch.train.trainer import NeoRLTrainer

    _check_overrides(args)
    overrides = {}
    if args.runs is not None:
        overrides["runs"] = args.runs
    if args.minutes is not None:
        overrides["minutes"] = args.minutes
    if args.seed is not None:
        overrides["seed"] = args.seed
    if args.device is not None:
        require_device("--device", args.device)
        agent = read_yaml(args.config).get("agent", {})
        overrides["agent"] = {**(agent if isinstance(agent, dict) else {}), "device": args.device}
    if args.implementation is not None:
        overrides["implementation"] = args.implementation
    config = load_train_config(args.config, overrides)
    out = Path(args.out) if args.out else Path("runs") / config.name
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} is a file; train writes a folder (its checkpoint, "
                          f"rewards, logs and agents)")
    trainer = NeoRLTrainer(config, out, progress=not args.no_progress)
    result = trainer.train(resume=not args.fresh)
    buffer = io.BytesIO()
    np.savez(buffer, rewards=result.rewards, green=result.green, red=result.red)
    write_atomically(out / "rewards.npz", buffer.getvalue())
    agents = save_train_agents(trainer, out / "agents")
    summary = summarize(result.rewards, BIN_SECONDS)
    speed = (f"{result.agent_steps_per_second:,.0f} agent-steps/s"
             if result.resumed_from_step < trainer.total_steps else
             "already trained (its checkpoint is at the end; --fresh trains again)")
    print(
        f"{config.name}: {config.runs} runs x {config.minutes:g} game-min; final proficiency "
        f"{summary.final_mean:.3f} +- {summary.final_half_width:.3f} R/s (95 % interval), "
        f"90 % of it after {summary.minutes_to_fraction:.2f} game-min; {speed}"
    )
    logs = trainer.tb_dir
    print(f"results: {out}   logs: " + (f"tensorboard --logdir {logs}"
                                        if config.logger == "tensorboard" else f"{logs}"))
    print(f"agents:  {agents}   (neorl-torch eval {agents}; neorl-torch watch {agents} --run 0 "
          f"--out run0.mp4)")
    return 0


def _check_overrides(args: argparse.Namespace) -> None:
    """``--runs``, ``--minutes`` and ``--seed`` of train and study, named as the flags."""
    from neorl_torch.config import MAX_MINUTES, MAX_RUNS, ConfigError, require_integer

    if args.runs is not None:
        require_integer("--runs", args.runs, 1)
        if args.runs > MAX_RUNS:
            raise ConfigError(f"--runs must be an integer in [1, {MAX_RUNS:,}], got --runs "
                              f"{args.runs}")
    if args.minutes is not None:
        _check_range("--minutes", args.minutes, MAX_MINUTES)
    if getattr(args, "seed", None) is not None:
        require_integer("--seed", args.seed, 0)


def save_train_agents(trainer: Any, folder: Path) -> Path:
    """Write every run's agent of a finished ``train`` under ``folder`` (run_0000.pt ...)."""
    from neorl_torch.config import to_dict
    from neorl_torch.train.agent_file import write_agent_file
    from neorl_torch.train.neorl_saved import neorl_payloads, saved_config

    config = trainer.config
    params = {"agent": to_dict(config.agent), "batch_seconds": config.batch_seconds}
    saved = saved_config(config.name, "waterworld", params, config.world_config(), config.seed,
                         config.minutes, trainer.agent)
    for payload in neorl_payloads(trainer.agent, saved, trainer.run_ids, trainer.step):
        write_agent_file(folder / f"run_{payload['run']:04d}.pt", payload)
    return folder


def _study(args: argparse.Namespace) -> int:
    from neorl_torch.studies.runner import run_study_command

    _check_overrides(args)
    return run_study_command(args)


def _plot(args: argparse.Namespace) -> int:
    from neorl_torch.studies.report import plot_command

    return plot_command(args)


def _compare(args: argparse.Namespace) -> int:
    from neorl_torch.studies.compare import compare_command

    return compare_command(args)


#: Bounds of the playback flags: past them a command would run for days or fill the memory.
MAX_EVAL_MINUTES = 100_000.0
MAX_FPS = 1000.0
MAX_FRAMES = 100_000
MAX_GRID = 200
#: Largest desire magnitude: the agents hold desire as float32.
MAX_DESIRE = float(np.finfo(np.float32).max)


def _check_playback_args(args: argparse.Namespace) -> None:
    """Refuse a bad ``eval`` / ``watch`` flag before any agent file is read."""
    from neorl_torch.config import ConfigError, is_number, require_device, require_integer, shown

    if args.desire is not None and not all(is_number(d) and abs(d) <= MAX_DESIRE
                                           for d in args.desire):
        raise ConfigError(f"--desire must be two numbers (green, red) in [-{MAX_DESIRE:g}, "
                          f"{MAX_DESIRE:g}], got {' '.join(map(shown, args.desire))}")
    if args.seed is not None:
        require_integer("--seed", args.seed, 0)
    for run in args.run if isinstance(args.run, list) else [args.run]:
        if run is not None:
            require_integer("--run", run, 0)
    require_device("--device", args.device)


def _check_range(flag: str, value: float, high: float) -> None:
    from neorl_torch.config import ConfigError, is_number, shown

    if not (is_number(value) and 0 < value <= high):
        raise ConfigError(f"{flag} must be a number in (0, {high:g}], got {flag} {shown(value)}")


def _eval(args: argparse.Namespace) -> int:
    from neorl_torch.playback.evaluate import eval_command

    _check_playback_args(args)
    _check_range("--minutes", args.minutes, MAX_EVAL_MINUTES)
    eval_command(args.path, args.minutes, args.seed, not args.no_learning, args.desire,
                 runs=args.run, device=args.device)
    return 0


def _watch(args: argparse.Namespace) -> int:
    from neorl_torch.config import ConfigError, require_integer
    from neorl_torch.playback import load_agent
    from neorl_torch.playback.watch import watch

    _check_playback_args(args)
    _check_range("--seconds", args.seconds, MAX_FRAMES)
    _check_range("--fps", args.fps, MAX_FPS)
    if round(args.seconds * args.fps) < 1:
        raise ConfigError(
            f"--seconds {args.seconds:g} at --fps {args.fps:g} makes no frame (seconds x fps "
            f"rounds to 0); at least 1"
        )
    if round(args.seconds * args.fps) > MAX_FRAMES:
        raise ConfigError(
            f"--seconds {args.seconds:g} at --fps {args.fps:g} makes "
            f"{round(args.seconds * args.fps):,} frames; at most {MAX_FRAMES:,}"
        )
    require_integer("--grid", args.grid, 1)
    if args.grid > MAX_GRID:
        raise ConfigError(f"--grid must be an integer in [1, {MAX_GRID}] (value-map cells per "
                          f"side), got --grid {args.grid}")
    agent = load_agent(args.path, runs=[args.run], device=args.device)
    if args.desire is not None and agent.kind != "neorl":
        raise ConfigError(
            f"--desire re-values neoRL agents only; {agent.paths[0]} holds a {agent.kind} "
            f"agent, which learned its values from reward"
        )
    frames = watch(agent, args.out, seconds=args.seconds, fps=args.fps, seed=args.seed,
                   learning=not args.no_learning, desire=args.desire, grid=args.grid)
    print(f"{args.out}: {frames} frames ({args.seconds:g} game s at {args.fps:g} fps) of run "
          f"{args.run} of {agent.config.get('arm', agent.kind)}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``neorl-torch`` command."""
    parser = argparse.ArgumentParser(prog="neorl-torch", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    train = sub.add_parser("train", help="train R independent neoRL runs of one config")
    train.add_argument("--config", required=True,
                       help="a YAML file, or the name of a shipped config")
    train.add_argument("--out", help="output folder (default runs/<name>)")
    train.add_argument("--runs", type=int, help="override the config's number of runs")
    train.add_argument("--minutes", type=float, help="override the game minutes per run")
    train.add_argument("--seed", type=int, help="override the seed")
    train.add_argument("--fresh", action="store_true", help="ignore an existing checkpoint")
    train.add_argument("--no-progress", action="store_true", help="no progress bar")
    train.add_argument("--device", help=_DEVICE_HELP)
    train.set_defaults(func=_train)

    study = sub.add_parser("study", help="run every arm of a study config, resumably")
    study.add_argument("config", help="a study YAML file, or the name of a shipped config "
                       "(e.g. quickstart)")
    study.add_argument("--out", help="output folder (default results/<name>)")
    study.add_argument("--workers", type=int, help="worker processes (default: CPU cores)")
    study.add_argument("--runs", type=int, help="override the runs of every arm")
    study.add_argument("--minutes", type=float, help="override the game minutes of every arm")
    study.add_argument("--no-progress", action="store_true", help="no progress bar")
    study.add_argument(
        "--backend", choices=("local", "ray"), default="local",
        help="local: worker processes on this machine (default); ray: Ray tasks, on a local "
             "Ray instance or the cluster at --address (pip install 'neorl-torch[ray]')",
    )
    study.add_argument("--address", help="with --backend ray: join this running Ray cluster "
                       "(e.g. HEAD:6379, or auto) instead of starting a local instance")
    study.add_argument(
        "--chunk-cpus", action="append", metavar="KIND=N",
        help="with --backend ray: CPUs (and threads) of one chunk of an arm kind (default 1), "
             "e.g. --chunk-cpus dqn=2",
    )
    study.add_argument("--retries", type=int, default=3,
                       help="with --backend ray: retries of a chunk that fails (default 3)")
    study.add_argument("--device", help=_DEVICE_HELP)
    study.add_argument("--keep-work", action="store_true",
                       help="keep work/ (the chunk checkpoints) when every run is written")
    study.set_defaults(func=_study)

    plot = sub.add_parser("plot", help="redraw a study's figure and table from its saved runs")
    plot.add_argument("folder", help="a study output folder")
    plot.add_argument(
        "--window", action="append", metavar="START-END",
        help="also print (and write windows.md) mean R/s over these game minutes, e.g. "
             "--window 10-15 --window 25-30",
    )
    plot.set_defaults(func=_plot)

    compare = sub.add_parser(
        "compare",
        help="compare the arms of several study folders: mean and IQM with intervals, "
             "probability of improvement, performance profiles (docs/statistics.md)",
        description="Compare the arms of study folders from their run files: mean R/s with its "
                    "95 % Student-t interval, IQM with its 95 % stratified-bootstrap interval, "
                    "the probability of improvement of every pair of learning arms, and (with "
                    "--out) performance profiles and sample-efficiency curves. Arms must have "
                    "run on the same worlds (task, env, seed, run ids); arms whose names clash "
                    "are named <study>/<arm>. See docs/statistics.md.",
    )
    compare.add_argument("folders", nargs="+", metavar="FOLDER", help="study output folders")
    compare.add_argument("--window", metavar="START-END",
                         help="score each run by its mean R/s over these game minutes (e.g. "
                              "25-30) instead of its final 10 %%")
    compare.add_argument("--out", metavar="DIR",
                         help="also write compare.md, compare.csv, compare_improvement.csv "
                              "and the figure compare.png here")
    compare.add_argument("--allow-different-worlds", action="store_true",
                         help="compare arms that did not run on the same worlds, labelled "
                              "(W1, W2, ...; † on each probability of improvement across "
                              "worlds), instead of refusing")
    compare.set_defaults(func=_compare)

    evaluate = sub.add_parser(
        "eval", help="run saved agents on fresh worlds: R/s with its interval, catches per second"
    )
    evaluate.add_argument("path", help="an agent file, or a folder of them (e.g. a study's "
                                       "agents/ or agents/<arm>/)")
    evaluate.add_argument("--minutes", type=float, default=2.0,
                          help="game minutes per run (default 2)")
    evaluate.add_argument("--desire", type=float, nargs=2, metavar=("G", "R"),
                          help="neoRL: desire of green and red for the evaluation (re-valuation "
                               "without relearning), e.g. --desire -1 1")
    evaluate.add_argument("--no-learning", action="store_true",
                          help="act only (by default agents keep learning as in training)")
    evaluate.add_argument("--seed", type=int,
                          help="seed of the fresh worlds (default: derived from the arm's seed)")
    evaluate.add_argument("--run", type=int, action="append",
                          help="only this run (repeatable; default: every run at PATH)")
    evaluate.add_argument("--device", default="cpu", help=_DEVICE_HELP)
    evaluate.set_defaults(func=_eval)

    show = sub.add_parser(
        "watch", help="a video of one saved agent: the world beside its value map"
    )
    show.add_argument("path", help="an agent file or a folder of one arm's agents")
    show.add_argument("--run", type=int, required=True, help="which run")
    show.add_argument("--out", required=True, help="the video: FILE.mp4 or FILE.gif")
    show.add_argument("--seconds", type=float, default=10.0,
                      help="game seconds to show (default 10)")
    show.add_argument("--fps", type=float, default=25.0, help="frames per second (default 25)")
    show.add_argument("--desire", type=float, nargs=2, metavar=("G", "R"),
                      help="neoRL: desire of green and red to watch with")
    show.add_argument("--no-learning", action="store_true", help="act only")
    show.add_argument("--seed", type=int, help="seed of the fresh world")
    show.add_argument("--grid", type=int, default=40, help="value-map cells per side")
    show.add_argument("--device", default="cpu", help=_DEVICE_HELP)
    show.set_defaults(func=_watch)

    for command in (train, study, evaluate, show):
        command.add_argument("--implementation", choices=IMPLEMENTATIONS,
                             help=_IMPLEMENTATION_HELP)
    args = parser.parse_args(argv)
    if getattr(args, "implementation", None) is not None:
        # The process default, which the worker processes a study starts inherit.
        os.environ[ENVIRONMENT_VARIABLE] = args.implementation
    from neorl_torch.config import CheckpointError, ConfigError
    from neorl_torch.train.agent_file import AgentFileError
    from neorl_torch.train.chunks import ChunksFailedError

    try:
        return args.func(args)
    except ConfigError as error:
        print(f"neorl-torch: config error: {error}", file=sys.stderr)
        return 2
    except AgentFileError as error:
        print(f"neorl-torch: {error}", file=sys.stderr)
        return 2
    except CheckpointError as error:
        hint = "; --fresh starts over" if args.command == "train" \
            and "--fresh" not in str(error) else ""
        print(f"neorl-torch: {error}{hint}", file=sys.stderr)
        return 2
    except OSError as error:
        # A read-only or full output folder, an --out that is a file, ...: the path and the
        # cause, not a traceback.
        where = f"{error.filename}: " if error.filename is not None else ""
        hint = ("; every run finished before it is kept: free some space and run the same "
                "command to resume") if error.errno == errno.ENOSPC else ""
        print(f"neorl-torch: {where}{error.strerror or error}{hint}", file=sys.stderr)
        return 2
    except ChunksFailedError as error:
        print(f"neorl-torch: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("neorl-torch: interrupted; finished work is saved, run the same command to resume",
              file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
