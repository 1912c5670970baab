"""The desire-switch measure: how fast behaviour follows a new desire (docs/desire-switch.md).

A neoRL arm with a ``desire_schedule`` changes what it wants at given game minutes. After each
switch to a desire whose favourite kind differs from the previous one's (green to red, say), the
measure reads the run's catches per 0.2 s bin (the run files' ``green`` and ``red`` arrays) in a
window of ``window`` game seconds:

- the **rate of the newly desired kind** (catches per second) and, for contrast, the rate of the
  kind desired before;
- the **latency**: game seconds from the switch to the end of the first bin that holds a catch of
  the newly desired kind (missing when the window holds none);
- and, before the switch, the rate of the then-desired kind over the same length of time.

Per run the switches are averaged (latency over the switches that had a catch); then the mean
over runs with a 95 % Student-t interval. ``python -m neorl_torch.studies.desire_switch STUDY``
prints the table for every arm with a schedule.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from neorl_torch.train.clock import BIN_SECONDS

KINDS = ("green", "red")


def favourite(desire: list[float]) -> int | None:
    """The kind a desire wants most (0 green, 1 red).

    None if neither is wanted (both <= 0) or both are wanted equally.
    """
    if max(desire) <= 0 or desire[0] == desire[1]:
        return None
    return int(desire[1] > desire[0])


def switches(schedule: list[dict[str, Any]], default: list[float]) -> list[tuple[float, int, int]]:
    """(minute, new favourite, old favourite) of every switch that changes the favourite kind."""
    out, previous = [], favourite(default)
    for entry in schedule:
        new = favourite(entry["desire"])
        if new is not None and previous is not None and new != previous and entry["minute"] > 0:
            out.append((entry["minute"], new, previous))
        if new is not None:
            previous = new
    return out


def run_measures(green: np.ndarray, red: np.ndarray, events: list[tuple[float, int, int]],
                 window: float = 10.0, bin_seconds: float = BIN_SECONDS) -> dict[str, float]:
    """One run's measures averaged over its switches.

    Args:
        green (ndarray [bins] int): green catches per bin.
        red (ndarray [bins] int): red catches per bin.
        events: from :func:`switches`.
        window (float): game seconds after (and before) each switch.
        bin_seconds (float): game seconds per bin.

    Returns:
        ``new_rate``, ``old_rate``, ``before_rate`` (catches/s), ``latency`` (s, NaN if no
        switch had a catch) and ``caught`` (share of switches with a catch of the new kind).
    """
    counts = np.stack([np.asarray(green), np.asarray(red)])  # [2, bins]
    width = round(window / bin_seconds)
    rows = []
    for minute, new, old in events:
        start = round(minute * 60 / bin_seconds)
        after = counts[:, start : start + width]
        before = counts[:, max(0, start - width) : start]
        if after.shape[1] < width or before.shape[1] < width:
            continue  # a switch too near the run's start or end to measure
        hits = np.flatnonzero(after[new] > 0)
        rows.append((after[new].sum() / window, after[old].sum() / window,
                     before[old].sum() / window,
                     (hits[0] + 1) * bin_seconds if hits.size else math.nan))
    if not rows:
        raise ValueError(f"no switch of the schedule can be measured with window={window} s "
                         f"in a run of {counts.shape[1] * bin_seconds:g} s")
    values = np.array(rows)
    latency = values[:, 3]
    return {"new_rate": float(values[:, 0].mean()), "old_rate": float(values[:, 1].mean()),
            "before_rate": float(values[:, 2].mean()),
            "latency": float(np.nanmean(latency)) if np.isfinite(latency).any() else math.nan,
            "caught": float(np.isfinite(latency).mean()), "switches": len(rows)}


def _interval(values: list[float], digits: int = 3) -> str:
    from neorl_torch.train.metrics import mean_interval

    finite = [v for v in values if math.isfinite(v)]
    if not finite:
        return "-"
    mean, half = mean_interval(finite)
    if not math.isfinite(half):
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {half:.{digits}f}"


def study_table(out: Path, window: float = 10.0) -> str:
    """The markdown table of every scheduled arm of a study folder."""
    from neorl_torch.studies.report import load_arm_runs
    from neorl_torch.studies.runs import stored_study

    study = stored_study(out)
    head = ("| arm | runs | switches per run | desired kind before, /s | new kind after, /s "
            "| old kind after, /s | latency to first new, s | switches with a new catch |")
    lines = [head, "|" + "---|" * 8]
    for arm in study.arms:
        schedule = (arm.params or {}).get("desire_schedule")
        if arm.kind != "neorl" or not schedule:
            continue
        from neorl_torch.train.neorl_params import check_desire_schedule

        default = list(((arm.params or {}).get("agent") or {}).get("desire", [1.0, -1.0]))
        events = switches(check_desire_schedule(schedule, arm.name), default)
        runs = [r for r in load_arm_runs(study, out, arm) if r["green"] is not None]
        if not runs:
            continue
        measured = [run_measures(r["green"], r["red"], events, window) for r in runs]
        col = {k: [m[k] for m in measured] for k in measured[0]}
        lines.append(
            f"| {arm.name} | {len(runs)} | {measured[0]['switches']} | "
            f"{_interval(col['before_rate'])} | {_interval(col['new_rate'])} | "
            f"{_interval(col['old_rate'])} | {_interval(col['latency'], 2)} | "
            f"{_interval(col['caught'], 2)} |"
        )
    if len(lines) == 2:
        raise ValueError(f"{out}: no neoRL arm with a desire_schedule has finished runs")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``python -m neorl_torch.studies.desire_switch STUDY [--window S]``."""
    parser = argparse.ArgumentParser(prog="python -m neorl_torch.studies.desire_switch",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("study", type=Path, help="a study folder (neorl-torch study --out)")
    parser.add_argument("--window", type=float, default=10.0,
                        help="game seconds after each switch (default 10)")
    args = parser.parse_args(argv)
    from neorl_torch.config import ConfigError

    try:
        if not (args.window > 0 and math.isfinite(args.window)):
            raise ValueError(f"--window must be > 0 game seconds, got {args.window}")
        print(study_table(args.study, args.window))
    except (ValueError, ConfigError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
