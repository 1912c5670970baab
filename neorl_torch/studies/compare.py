"""``neorl-torch compare FOLDER [FOLDER ...]``: the arms of several study folders, side by side.

From the run files alone (as ``neorl-torch plot``), per arm: its mean R/s with the 95 % Student-t
interval, its IQM with the 95 % stratified-bootstrap interval, and for every pair of learning
arms the probability of improvement, over each run's final 10 % or over ``--window A-B``
(:mod:`neorl_torch.studies.stats`, docs/statistics.md); the performance profiles and
sample-efficiency curves with ``--out DIR``.

Arms are compared only when they ran on the same worlds: the same task, the same resolved world
config (``env`` in study.json), the same study seed and the same run ids. Run r of arm A of a
study draws its world from (seed, A, r), so arms with that in common are compared exactly as if
they were arms of one study. Otherwise the command refuses (exit 2), naming the arms and what
differs; ``--allow-different-worlds`` compares them anyway and labels every such arm and pair.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from neorl_torch.config import ConfigError
from neorl_torch.studies.arm_statistics import (
    IMPROVEMENT_NOTE,
    ArmScores,
    arm_iqm,
    arm_scores,
    improvement_csv,
    improvement_markdown,
    improvement_matrix,
    iqm_cell,
    plot_arm_statistics,
)
from neorl_torch.studies.report import load_arm_runs, parse_window, write_text
from neorl_torch.studies.runs import stored_study, unmatched_reason
from neorl_torch.studies.spec import ArmSpec, StudySpec
from neorl_torch.train.metrics import mean_interval


@dataclass
class ComparedArm:
    """An arm of one of the folders, with its finished runs."""

    folder: Path
    study: StudySpec
    arm: ArmSpec
    runs: list[dict[str, Any]]
    label: str = ""

    @property
    def run_ids(self) -> list[int]:
        """The ids of its finished runs, in order."""
        return [int(run["meta"]["run"]) for run in self.runs]

    def world(self) -> dict[str, Any]:
        """What decides the worlds its runs met: task, world config, study seed, run ids."""
        return {"task": self.study.task,
                "env": json.loads(json.dumps(dataclasses.asdict(self.study.world()))),
                "seed": self.study.seed, "run ids": self.run_ids}


def load_folder(folder: Path) -> list[ComparedArm]:
    """The arms of a study folder that have finished runs; ConfigError if there is none."""
    if not folder.exists():
        raise ConfigError(f"{folder} does not exist; compare needs study output folders")
    if not folder.is_dir():
        raise ConfigError(f"{folder} is not a folder; compare needs study output folders")
    study = stored_study(folder)
    arms = [ComparedArm(folder, study, arm, load_arm_runs(study, folder, arm))
            for arm in study.arms]
    if not any(arm.runs for arm in arms):
        reasons = "; ".join(f"arm {a.name!r}: {unmatched_reason(study, folder, a)}"
                            for a in study.arms)
        raise ConfigError(f"no finished run in {folder} matches its study.json ({reasons})")
    for arm in arms:
        if not arm.runs:
            print(f"neorl-torch: {folder}: arm {arm.arm.name!r} left out: "
                  f"{unmatched_reason(study, folder, arm.arm)}", file=sys.stderr)
    return [arm for arm in arms if arm.runs]


def label_arms(arms: list[ComparedArm]) -> None:
    """Labels: the name; ``<study>/<name>`` where names clash; else ``<folder>/<name>``."""
    def unique(labels: list[str]) -> set[str]:
        return {label for label in labels if labels.count(label) == 1}

    names = [arm.arm.name for arm in arms]
    studies = [f"{arm.study.name}/{arm.arm.name}" for arm in arms]
    paths = [f"{arm.folder}/{arm.arm.name}" for arm in arms]
    for i, arm in enumerate(arms):
        if names[i] in unique(names):
            arm.label = names[i]
        elif studies[i] in unique(studies):
            arm.label = studies[i]
        else:
            arm.label = paths[i]


def _run_ranges(ids: list[int]) -> str:
    """``[0, 1, 2, 5]`` -> ``"0-2, 5"``."""
    parts, start = [], None
    for k, run in enumerate(ids):
        if start is None:
            start = run
        if k + 1 == len(ids) or ids[k + 1] != run + 1:
            parts.append(f"{start}" if start == run else f"{start}-{run}")
            start = None
    return ", ".join(parts) or "none"


def world_differences(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    """What differs between two worlds (of :meth:`ComparedArm.world`), one phrase each."""
    found = []
    if a["task"] != b["task"]:
        found.append(f"task {a['task']} vs {b['task']}")
    if a["seed"] != b["seed"]:
        found.append(f"seed {a['seed']} vs {b['seed']}")
    if a["task"] == b["task"]:
        for key in sorted(set(a["env"]) | set(b["env"])):
            if a["env"].get(key) != b["env"].get(key):
                found.append(f"env.{key} {a['env'].get(key)!r} vs {b['env'].get(key)!r}")
    if a["run ids"] != b["run ids"]:
        found.append(f"runs {_run_ranges(a['run ids'])} vs {_run_ranges(b['run ids'])}")
    return found


def group_worlds(arms: list[ComparedArm]) -> tuple[list[dict[str, Any]], list[int]]:
    """The distinct worlds, in order of first use, and each arm's index into them."""
    worlds: list[dict[str, Any]] = []
    index = []
    for arm in arms:
        world = arm.world()
        if world not in worlds:
            worlds.append(world)
        index.append(worlds.index(world))
    return worlds, index


def _world_lines(arms: list[ComparedArm], worlds: list[dict[str, Any]],
                 index: list[int]) -> list[str]:
    """One line per world: the arms on it, and how it differs from W1."""
    lines = []
    for w, world in enumerate(worlds):
        members = ", ".join(arm.label for arm, i in zip(arms, index, strict=True) if i == w)
        what = (f"task {world['task']}, seed {world['seed']}, runs {_run_ranges(world['run ids'])}"
                if w == 0 else "differs from W1 in " + "; ".join(
                    world_differences(worlds[0], world)))
        lines.append(f"- W{w + 1}: {what} ({members})")
    return lines


def refuse_different_worlds(arms: list[ComparedArm], worlds: list[dict[str, Any]],
                            index: list[int]) -> None:
    """ConfigError naming the arms of each world and what differs (more than one world)."""
    lines = _world_lines(arms, worlds, index)
    raise ConfigError(
        "the arms did not run on the same worlds (task, env, seed and run ids must match):\n"
        + "\n".join(lines)
        + "\n--allow-different-worlds compares them anyway, labelled (W1, W2, ...; † on each "
          "probability of improvement across worlds)"
    )


def compare_tables(arms: list[ComparedArm], scored: list[ArmScores], index: list[int],
                   worlds: list[dict[str, Any]], what: str) -> tuple[str, str, str]:
    """(markdown, compare.csv, improvement csv) of the comparison."""
    matrix = improvement_matrix(scored)
    crossing = {pair for pair in matrix if index[pair[0]] != index[pair[1]]}
    several = len(worlds) > 1
    lines = [f"# compare: {', '.join(dict.fromkeys(str(a.folder) for a in arms))}", "",
             f"Score of a run: {what}.", "",
             "| arm | kind |" + (" worlds |" if several else "")
             + " runs | game min | mean R/s | 95 % interval | IQM | IQM 95 % interval |",
             "|---|---|" + ("---|" if several else "") + "---:|---:|---:|---:|---:|---:|"]
    rows = []
    for arm, score, w in zip(arms, scored, index, strict=True):
        mean = mean_interval(score.scores)
        iqm = arm_iqm(score)
        half = "" if math.isnan(mean.half_width) else f"± {mean.half_width:.3f}"
        lines.append(f"| {arm.label} | {arm.arm.kind} |" + (f" W{w + 1} |" if several else "")
                     + f" {len(arm.runs)} | {arm.study.arm_minutes(arm.arm):g} | "
                     f"{mean.mean:.3f} | {half} | {' | '.join(iqm_cell(iqm))} |")
        rows.append({"arm": arm.label, "folder": str(arm.folder), "study": arm.study.name,
                     "name": arm.arm.name, "kind": arm.arm.kind, "worlds": f"W{w + 1}",
                     "runs": len(arm.runs), "minutes": arm.study.arm_minutes(arm.arm),
                     "mean": mean.mean, "interval95": mean.half_width, "iqm": iqm.value,
                     "iqm_low95": iqm.low, "iqm_high95": iqm.high})
    lines += ["", "Mean R/s with its 95 % Student-t interval over runs; IQM: the mean of the "
              "middle 50 % of the runs, with its 95 % stratified-bootstrap interval "
              "(docs/statistics.md).", ""]
    lines += ["Worlds (task, env, seed, run ids):", *_world_lines(arms, worlds, index), ""]
    if len({arm.study.arm_minutes(arm.arm) for arm in arms}) > 1 and what.startswith("final"):
        lines += ["The arms ran different game minutes: a final R/s is over the last 10 % of "
                  "each arm's own run; --window A-B compares the same minutes.", ""]
    table = improvement_markdown(scored, matrix, crossing)
    if table:
        lines += ["## Probability of improvement", "", *table, "", IMPROVEMENT_NOTE]
        if crossing:
            lines.append("† the two arms did not run on the same worlds "
                         "(--allow-different-worlds).")
        lines.append("")
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    return "\n".join(lines), buffer.getvalue(), improvement_csv(scored, matrix) if matrix else ""


def compare_command(args: argparse.Namespace) -> int:
    """``neorl-torch compare``: print (and with ``--out`` write) the comparison."""
    folders = [Path(f) for f in args.folders]
    resolved = [f.resolve() for f in folders]
    for i, folder in enumerate(resolved):
        if folder in resolved[:i]:
            raise ConfigError(f"{folders[i]} is given twice; name each study folder once")
    window = parse_window(args.window) if args.window is not None else None
    arms = [arm for folder in folders for arm in load_folder(folder)]
    label_arms(arms)
    if window is not None:
        short = [f"{arm.label} ({arm.study.arm_minutes(arm.arm):g} min)" for arm in arms
                 if window[1] > arm.study.arm_minutes(arm.arm)]
        if short:
            raise ConfigError(f"--window {window[0]:g}-{window[1]:g} ends after the runs of "
                              f"{', '.join(short)}; choose a window every arm ran through")
    worlds, index = group_worlds(arms)
    if len(worlds) > 1 and not args.allow_different_worlds:
        refuse_different_worlds(arms, worlds, index)
    scored = [arm_scores(arm.label, arm.arm.name, arm.arm.kind,
                         np.stack([r["rewards"] for r in arm.runs]), window) for arm in arms]
    what = ("final R/s (the mean R/s over the last 10 % of the run)" if window is None
            else f"R/s over game minutes {window[0]:g}-{window[1]:g}")
    markdown, table_csv, pairs_csv = compare_tables(arms, scored, index, worlds, what)
    print(markdown)
    if args.out is None:
        print("(--out DIR writes compare.md, compare.csv, compare_improvement.csv and the "
              "figure compare.png)")
        return 0
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} is a file; it must be a folder (created if missing)")
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "compare.md", markdown)
    write_text(out / "compare.csv", table_csv)
    if pairs_csv:
        write_text(out / "compare_improvement.csv", pairs_csv)
    else:  # fewer than two learning arms: no pairs (and no table left from an earlier compare)
        (out / "compare_improvement.csv").unlink(missing_ok=True)
    score_name = "final R/s (last 10 %)" if window is None else \
        f"R/s over minutes {window[0]:g}-{window[1]:g}"
    plot_arm_statistics(scored, out / "compare.png", title="compare", score_name=score_name)
    print(f"table:  {out / 'compare.md'}  {out / 'compare.csv'}"
          + (f"  {out / 'compare_improvement.csv'}" if pairs_csv else ""))
    print(f"figure: {out / 'compare.png'}")
    return 0
