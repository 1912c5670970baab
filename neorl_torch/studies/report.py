"""A study's tables and figure, from its saved run files alone.

:func:`write_summary` writes ``summary.csv``, ``summary.md`` and ``proficiency.png`` (per arm:
final proficiency with a 95 % Student-t interval over runs, its interquartile mean (IQM) with a
stratified-bootstrap interval, time to 90 % of it, agent-steps per second, task metrics),
``improvement.csv`` (the probability of improvement of every pair of learning arms, also in
summary.md) and ``statistics.png`` (performance profiles and sample-efficiency curves; see
docs/statistics.md); :func:`window_table` gives mean R/s and its IQM per game-minute window;
``neorl-torch plot`` redraws them all (:func:`plot_command`).
"""

from __future__ import annotations

import argparse
import csv
import io
import math
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np

from neorl_torch.config import ConfigError
from neorl_torch.files import write_atomically
from neorl_torch.studies.arm_statistics import (
    IMPROVEMENT_NOTE,
    ArmScores,
    arm_iqm,
    arm_scores,
    improvement_csv,
    improvement_markdown,
    improvement_matrix,
    iqm_cell,
)
from neorl_torch.studies.grid import grid_tables
from neorl_torch.studies.runs import (
    arm_fingerprint,
    expected_bins,
    read_run,
    run_path,
    stored_study,
    unmatched_reason,
)
from neorl_torch.studies.spec import ArmSpec, StudySpec
from neorl_torch.studies.stats import Estimate
from neorl_torch.train.metrics import (
    BIN_SECONDS,
    mean_interval,
    reward_rate,
    summarize,
    window_rate,
)


# ---------------------------------------------------------------------- tables and figure
def load_arm_runs(study: StudySpec, out: Path, arm: ArmSpec) -> list[dict[str, Any]]:
    """The finished runs of an arm (valid files only), in run order."""
    fingerprint, nbins = arm_fingerprint(study, arm), expected_bins(study, arm)
    runs = []
    for run in range(study.arm_runs(arm)):
        data = read_run(run_path(out, arm, run), fingerprint, nbins)
        if data is not None:
            runs.append(data)
    return runs


def write_summary(
    study: StudySpec, out: Path, runs_by_arm: dict[str, list[dict[str, Any]]] | None = None
) -> list[dict[str, Any]]:
    """Write summary.csv, summary.md, proficiency.png, improvement.csv and statistics.png.

    On the water maze, also escape_latency.png (escape latency by trial number) from the arms
    whose runs kept their trials.

    ``runs_by_arm`` (arm name -> :func:`load_arm_runs`) saves reading the files again.
    """
    from neorl_torch.studies.arm_statistics import plot_arm_statistics
    from neorl_torch.studies.plots import plot_escape_latency_by_trial, plot_proficiency

    rows, curves, trials, scored = [], {}, {}, []
    reference: dict[str, list[str]] = {}  # arm -> what ran its reference code, and why
    for arm in study.arms:
        runs = (runs_by_arm[arm.name] if runs_by_arm is not None
                else load_arm_runs(study, out, arm))
        row = {"arm": arm.name, "kind": arm.kind, "runs": len(runs),
               "runs_planned": study.arm_runs(arm), "minutes": study.arm_minutes(arm)}
        if runs:
            rewards = np.stack([r["rewards"] for r in runs])
            curves[f"{arm.name}"] = rewards
            if all("trials" in r["meta"] for r in runs):
                trials[arm.name] = [np.asarray(r["meta"]["trials"], float) for r in runs]
            summary = summarize(rewards, BIN_SECONDS)
            chunks = {r["meta"]["chunk"]: r["meta"] for r in runs}
            notes = [note for m in chunks.values() for note in m.get("reference_code", [])]
            if notes:
                reference[arm.name] = list(dict.fromkeys(notes))
            scored.append(arm_scores(arm.name, arm.name, arm.kind, rewards))
            iqm = arm_iqm(scored[-1])
            row.update(
                final_proficiency=summary.final_mean,
                interval95=summary.final_half_width,
                minutes_to_90=summary.minutes_to_fraction,
                agent_steps_per_s=float(
                    np.mean([m["agent_steps_per_second"] for m in chunks.values()])
                ),
                wall_seconds=float(sum(m["chunk_wall_seconds"] for m in chunks.values())),
                iqm=iqm.value, iqm_low95=iqm.low, iqm_high95=iqm.high,
            )
            for name in sorted({k for r in runs for k in r["meta"].get("metrics", {})}):
                values = np.array([r["meta"]["metrics"].get(name, np.nan) for r in runs], float)
                values = values[np.isfinite(values)]
                if values.size:
                    interval = mean_interval(values)
                    row[name] = interval.mean
                    row[f"{name}_interval95"] = interval.half_width
        rows.append(row)
    matrix = improvement_matrix(scored)
    write_text(out / "summary.csv", _csv(rows))
    write_text(out / "summary.md",
               _markdown(study, rows, improvement_section(scored, matrix), reference))
    if matrix:
        write_text(out / "improvement.csv", improvement_csv(scored, matrix))
    else:  # fewer than two learning arms with runs: no pairs (and no stale table)
        (out / "improvement.csv").unlink(missing_ok=True)
    grids = grid_tables(rows, study.arms)
    if grids:
        write_text(out / "grid.md", grids)
    if curves:
        plot_proficiency(curves, BIN_SECONDS, out / "proficiency.png", title=study.name)
        plot_arm_statistics(scored, out / "statistics.png", title=study.name)
    if trials:
        timeout = study.world().trial_timeout_seconds if study.task == "watermaze" else None
        plot_escape_latency_by_trial(trials, out / "escape_latency.png", title=study.name,
                                     timeout_seconds=timeout)
    return rows


#: summary.csv's first columns, in order (task metrics follow, sorted). The IQM's came last, so
#: that the columns before them kept their places.
_COLUMNS = ("arm", "kind", "runs", "minutes", "final_proficiency", "interval95", "minutes_to_90",
            "agent_steps_per_s", "wall_seconds", "iqm", "iqm_low95", "iqm_high95")


def improvement_section(scored: list[ArmScores], matrix: dict, what: str = "final R/s"
                        ) -> list[str]:
    """Markdown lines: the probability-of-improvement matrix under a heading (none if < 2)."""
    table = improvement_markdown(scored, matrix)
    if not table:
        return []
    return [f"## Probability of improvement ({what})", "", *table, "", IMPROVEMENT_NOTE, ""]


def _csv(rows: list[dict[str, Any]]) -> str:
    extra = sorted({k for row in rows for k in row if k not in _COLUMNS and k != "runs_planned"})
    columns = [*_COLUMNS, *extra]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: row.get(k, "") for k in columns})
    return buffer.getvalue()


def _markdown(study: StudySpec, rows: list[dict[str, Any]], improvement: list[str],
              reference: dict[str, list[str]] | None = None) -> str:
    """The text of summary.md.

    The table, what its columns mean, the arms that ran reference code (and why), and the
    probabilities of improvement.
    """
    lines = [
        f"# {study.name}",
        "",
        study.description.strip() if study.description else "",
        "",
        "| arm | runs | game min | final R/s (last 10 %) | 95 % interval | IQM | IQM 95 % interval "
        "| min to 90 % | agent-steps/s | wall s |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    extra = sorted({k for row in rows for k in row if k.endswith("_interval95")})
    extra = [k[: -len("_interval95")] for k in extra]
    if extra:
        lines[4] = lines[4] + "".join(f" {name} (mean ± 95 %) |" for name in extra)
        lines[5] = lines[5] + "---:|" * len(extra)
    for row in rows:
        if "final_proficiency" not in row:
            lines.append(f"| {row['arm']} | 0/{row['runs_planned']} | {row['minutes']:g} "
                         "| | | | | | | |")
            continue
        runs = f"{row['runs']}" + ("" if row["runs"] == row["runs_planned"]
                                   else f"/{row['runs_planned']}")
        iqm, iqm_interval = iqm_cell(Estimate(row["iqm"], row["iqm_low95"], row["iqm_high95"]))
        lines.append(
            f"| {row['arm']} | {runs} | {row['minutes']:g} | {row['final_proficiency']:.3f} | "
            f"± {row['interval95']:.3f} | {iqm} | {iqm_interval} | {row['minutes_to_90']:.2f} | "
            f"{row['agent_steps_per_s']:,.0f} | {row['wall_seconds']:,.0f} |"
            + "".join(
                f" {row[name]:.2f} ± {row[name + '_interval95']:.2f} |" if name in row else " |"
                for name in extra
            )
        )
    lines += ["", "Final proficiency: mean over runs of each run's reward rate over the last 10 % "
              "of its game time; interval: 95 % Student-t over runs; IQM: interquartile mean of "
              "the same per-run values (the mean of the middle 50 % of runs) with its 95 % "
              "stratified-bootstrap interval (docs/statistics.md); min to 90 %: game minutes "
              "until the smoothed mean curve first reaches 90 % of the final proficiency; "
              "agent-steps/s: per worker process (env step + action + learning).", ""]
    if reference:  # one line per arm: what could not take its compiled twin, and why
        lines += ["Reference code: these arms ran (part of) the readable reference code, not its "
                  "compiled twin, for the reasons given (the same results, slower; docs/design.md, "
                  "\"Reference code and compiled twins\"):", ""]
        lines += [f"- {arm}: {'; '.join(notes)}" for arm, notes in reference.items()]
        lines += [""]
    lines += improvement
    return "\n".join(lines)


def write_text(path: Path, text: str) -> None:
    """Write a text file atomically (a temporary file, then a rename)."""
    write_atomically(path, text.encode())


def print_outputs(study: StudySpec, out: Path, rows: list[dict[str, Any]]) -> None:
    """Print the summary table and where the outputs are."""
    print((out / "summary.md").read_text())
    grids = any(arm.grid_of for arm in study.arms)
    if grids:
        print((out / "grid.md").read_text())
    print(f"table:  {out / 'summary.md'}  {out / 'summary.csv'}"
          + (f"  {out / 'improvement.csv'}" if (out / "improvement.csv").exists() else "")
          + (f"  grids: {out / 'grid.md'}" if grids else ""))
    print(f"figure: {out / 'proficiency.png'}"
          + (f"  {out / 'statistics.png'}" if (out / "statistics.png").exists() else ""))
    from neorl_torch.train.logs import LOG_FOLDERS

    logs = out / LOG_FOLDERS[study.logger]
    print(f"logs:   tensorboard --logdir {logs}" if study.logger == "tensorboard"
          else f"logs:   {logs} ({study.logger})")
    if study.save_agents:
        print(f"agents: {out / 'agents'}   (neorl-torch eval / watch)")


def plot_command(args: argparse.Namespace) -> int:
    """``neorl-torch plot <folder>``: redraw from saved runs."""
    out = Path(args.folder)
    study = stored_study(out)
    windows = [parse_window(text) for text in getattr(args, "window", None) or []]
    runs_by_arm = {arm.name: load_arm_runs(study, out, arm) for arm in study.arms}
    if not any(runs_by_arm.values()):
        reasons = "; ".join(f"arm {a.name!r}: {unmatched_reason(study, out, a)}"
                            for a in study.arms)
        raise ConfigError(
            f"no finished run in {out} matches its study.json ({reasons}); summary.md and the "
            f"figure are left as they were"
        )
    for arm in study.arms:
        if not runs_by_arm[arm.name]:
            print(f"neorl-torch: arm {arm.name!r}: {unmatched_reason(study, out, arm)}",
                  file=sys.stderr)
    # Bad windows fail before anything is written.
    table = window_table(study, runs_by_arm, windows) if windows else None
    rows = write_summary(study, out, runs_by_arm)
    print_outputs(study, out, rows)
    if table is not None:
        write_text(out / "windows.md", table)
        print(table)
        print(f"windows: {out / 'windows.md'}")
    return 0


def parse_window(text: str) -> tuple[float, float]:
    """``"10-15"`` -> ``(10.0, 15.0)`` game minutes; a ConfigError names a malformed window."""
    match = re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*-\s*(\d+(?:\.\d+)?)\s*", str(text))
    if match is None or float(match[1]) >= float(match[2]):
        raise ConfigError(
            f"--window must be START-END in game minutes with START < END (e.g. 10-15), "
            f"got {text!r}"
        )
    return float(match[1]), float(match[2])


def window_table(study: StudySpec, runs_by_arm: dict[str, list[dict[str, Any]]],
                 windows: list[tuple[float, float]]) -> str:
    """Markdown: per arm, mean R/s and its IQM over each game-minute window, with intervals.

    After the means with their 95 % Student-t intervals, the IQM of each window with its
    stratified-bootstrap interval, and each window's probabilities of improvement
    (docs/statistics.md).

    ``runs_by_arm`` maps each arm's name to its finished runs (:func:`load_arm_runs`).

    An arm shorter than a window gets "-" in that cell (its minutes are in the table); a window
    past every arm's end is a ConfigError. An arm with no finished run is listed with 0 runs.
    """
    longest = max(study.arm_minutes(arm) for arm in study.arms)
    for start, end in windows:
        if end > longest:
            raise ConfigError(
                f"--window {start:g}-{end:g} ends after every arm of {study.name} (the longest "
                f"runs {longest:g} game minutes)"
            )
    head = "| arm | runs | game min |" + "".join(f" minutes {a:g}-{b:g} |" for a, b in windows)
    lines = [f"# {study.name}: mean R/s per game-minute window", "", head,
             "|---|---:|---:|" + "---:|" * len(windows)]
    for arm in study.arms:
        runs = runs_by_arm[arm.name]
        minutes = study.arm_minutes(arm)
        if not runs:
            lines.append(f"| {arm.name} | 0 | {minutes:g} |" + " |" * len(windows))
            continue
        rates = reward_rate(np.stack([r["rewards"] for r in runs]), BIN_SECONDS)
        cells = []
        for start, end in windows:
            if end > minutes:
                cells.append("-")
                continue
            interval = mean_interval(window_rate(rates, start, end, BIN_SECONDS))
            half = "" if math.isnan(interval.half_width) else f" ± {interval.half_width:.3f}"
            cells.append(f"{interval.mean:.3f}{half}")
        lines.append(f"| {arm.name} | {len(runs)} | {minutes:g} |"
                     + "".join(f" {c} |" for c in cells))
    lines += ["", "Per run, the mean reward rate over the window's 0.2 s bins; then the mean "
              "over runs with a 95 % Student-t interval.", ""]
    lines += _window_statistics(study, runs_by_arm, windows)
    return "\n".join(lines)


def _window_statistics(study: StudySpec, runs_by_arm: dict[str, list[dict[str, Any]]],
                       windows: list[tuple[float, float]]) -> list[str]:
    """The IQM of each window (a table) and each window's probabilities of improvement."""
    head = "| arm | runs |" + "".join(f" IQM {a:g}-{b:g} | 95 % interval |" for a, b in windows)
    lines = ["## IQM of R/s per game-minute window", "", head,
             "|---|---:|" + "---:|---:|" * len(windows)]
    # Per window, the arms that ran past its end, scored by their mean R/s over it.
    scored = [{arm.name: arm_scores(arm.name, arm.name, arm.kind,
                                    np.stack([r["rewards"] for r in runs_by_arm[arm.name]]),
                                    (start, end))
               for arm in study.arms if runs_by_arm[arm.name] and end <= study.arm_minutes(arm)}
              for start, end in windows]
    for arm in study.arms:
        cells = []
        for window in scored:
            if arm.name in window:
                cells += list(iqm_cell(arm_iqm(window[arm.name])))
            else:  # no run, or the arm ended before the window did
                cells += ["-" if runs_by_arm[arm.name] else "", ""]
        lines.append(f"| {arm.name} | {len(runs_by_arm[arm.name])} |"
                     + "".join(f" {c} |" for c in cells))
    lines += ["", "IQM: the mean of the middle 50 % of the runs' window R/s, with its 95 % "
              "stratified-bootstrap interval (docs/statistics.md).", ""]
    for (start, end), window in zip(windows, scored, strict=True):
        arms = list(window.values())
        lines += improvement_section(arms, improvement_matrix(arms),
                                     f"R/s over minutes {start:g}-{end:g}")
    return lines
