"""Figures in the paper's style: proficiency (R/s) against minutes of game time, one curve per arm.

matplotlib is imported inside the functions and drawn on its Agg canvas directly (no pyplot), so
importing this module costs nothing and plotting never touches the caller's backend or pyplot's
global figures.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from neorl_torch.train.metrics import (
    DEFAULT_CUTOFF_PER_MINUTE,
    DEFAULT_ORDER,
    bin_minutes,
    butterworth_smooth,
    mean_interval,
    reward_rate,
)


def _import_matplotlib() -> tuple[Any, Any, Any]:
    """Returns matplotlib's ``Figure``, ``FigureCanvasAgg`` and colormap registry."""
    try:
        from matplotlib import colormaps
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as error:  # a core dependency, but say how to get it back
        raise ImportError(
            "plotting needs matplotlib: pip install 'matplotlib>=3.8' (or reinstall neorl-torch)"
        ) from error
    return Figure, FigureCanvasAgg, colormaps


def arm_colors(num_arms: int) -> list[tuple[float, float, float, float]]:
    """Distinct colours for ``num_arms`` curves.

    Up to 10 arms take ``tab10``. Up to 20 take ``tab20`` with its 10 dark shades first and their
    light partners after, so the first 10 stay as distinct as ``tab10``. More arms sample
    ``turbo`` evenly.

    Args:
        num_arms (int): number of curves, >= 0.

    Returns:
        list of RGBA tuples, one per arm.

    Raises:
        ValueError: if ``num_arms`` is negative or not an integer.
    """
    if isinstance(num_arms, bool) or not isinstance(num_arms, (int, np.integer)) or num_arms < 0:
        raise ValueError(f"num_arms must be a non-negative integer, got num_arms={num_arms!r}")
    _, _, colormaps = _import_matplotlib()
    if num_arms <= 10:
        cmap = colormaps["tab10"]
        return [tuple(cmap(i)) for i in range(num_arms)]
    if num_arms <= 20:
        cmap = colormaps["tab20"]
        order = list(range(0, 20, 2)) + list(range(1, 20, 2))
        return [tuple(cmap(i)) for i in order[:num_arms]]
    cmap = colormaps["turbo"]
    return [tuple(cmap(x)) for x in np.linspace(0.05, 0.95, num_arms)]


def _check_curves(curves: Any) -> dict[str, np.ndarray]:
    if not isinstance(curves, Mapping) or len(curves) == 0:
        raise ValueError(
            "curves must be a non-empty mapping {arm name: binned rewards [R, nbins]}, "
            f"got curves={curves!r}"
        )
    checked = {}
    for name, binned in curves.items():
        if not isinstance(name, str):
            raise ValueError(f"curves keys must be arm names (str), got key {name!r}")
        array = np.asarray(
            binned.detach().cpu().numpy() if hasattr(binned, "detach") else binned,
            dtype=np.float64,
        )
        if array.ndim != 2 or array.shape[0] == 0 or array.shape[1] == 0:
            raise ValueError(
                f"curves[{name!r}] must be a 2-D array [R, nbins] of binned rewards with at least "
                f"one run and one bin, got shape {array.shape}"
            )
        if not np.all(np.isfinite(array)):
            raise ValueError(f"curves[{name!r}] must contain only finite numbers, got NaN or inf")
        checked[name] = array
    return checked


def _save_atomically(fig: Any, path: Path, dpi: int) -> None:
    """Writes ``fig`` as PNG to a temporary file beside ``path``, then renames it onto ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    # A unique name opened with O_EXCL; mode 0o666 lets the umask decide the permissions
    # (tempfile.mkstemp would leave the figure readable by its owner only).
    tmp_name = str(path.parent / f".{path.name}.{os.getpid()}.{uuid.uuid4().hex}.tmp")
    handle = os.open(tmp_name, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(handle, "wb") as tmp:
            fig.savefig(tmp, format="png", dpi=dpi)
        os.replace(tmp_name, path)
    except BaseException:
        if os.path.exists(tmp_name):
            os.remove(tmp_name)
        raise


def plot_proficiency(
    curves: Mapping[str, Any],
    bin_seconds: float,
    path: str | os.PathLike[str],
    title: str | None = None,
    *,
    smoothing: float | None = DEFAULT_CUTOFF_PER_MINUTE,
    order: int = DEFAULT_ORDER,
    confidence: float = 0.95,
    dpi: int = 150,
) -> Path:
    """Plots proficiency against game time for several arms and saves it as a PNG.

    For each arm, each run's binned rewards become a reward rate (R/s) and are smoothed with the
    Butterworth low-pass of :func:`neorl_torch.train.metrics.butterworth_smooth`; the line is the
    mean over runs and the shaded band the ``confidence`` Student-t interval over runs of the
    smoothed curves. Smoothing each run before the interval (rather than smoothing the per-bin
    interval) gives the interval of the smoothed mean itself; the line equals the smoothed mean
    because the filter is linear. With one run the band is left out. The x-axis is game minutes
    since the agent was created (bin centres), the y-axis proficiency in R/s, with a light line at
    0.

    The PNG is written to a temporary file in the same folder (created if missing) and renamed
    onto ``path`` with ``os.replace``, so a reader never sees a half-written figure.

    Args:
        curves (Mapping[str, array [R, nbins]]): per arm name, the summed reward per bin of each
            of its R runs (as from :func:`neorl_torch.train.metrics.bin_rewards`, not divided by
            ``bin_seconds``). Arms may have different R and nbins. Drawn in the mapping's order.
        bin_seconds (float): game seconds per bin (the paper: 0.2 s).
        path (str or PathLike): where to write the PNG.
        title (str, optional): figure title; none when None.
        smoothing (float, optional): Butterworth cutoff in cycles per game-minute; None plots the
            raw per-bin rates. Defaults to 1 cycle per minute.
        order (int): Butterworth order. Defaults to 2.
        confidence (float): confidence level of the band, in (0, 1). Defaults to 0.95.
        dpi (int): resolution of the PNG. Defaults to 150.

    Returns:
        Path: the path written.

    Raises:
        ValueError: if ``curves`` is empty, not a mapping of names to finite [R, nbins] arrays, or
            another argument is out of range.
    """
    arms = _check_curves(curves)
    if isinstance(dpi, bool) or not isinstance(dpi, (int, np.integer)) or dpi <= 0:
        raise ValueError(f"dpi must be a positive integer, got dpi={dpi!r}")
    path = Path(path)
    figure_cls, canvas_cls, _ = _import_matplotlib()

    many = len(arms) > 6  # then the legend goes to the right of the axes, off the curves
    fig = figure_cls(figsize=(9.0 if many else 7.0, 4.2), layout="constrained")
    canvas_cls(fig)
    ax = fig.add_subplot()
    ax.axhline(0.0, color="0.75", linewidth=0.8, zorder=0)
    colors = arm_colors(len(arms))
    linestyles = ("-", "--", "-.", ":")
    end = 0.0  # game minutes at the end of the longest arm
    for index, (name, binned) in enumerate(arms.items()):
        rates = reward_rate(binned, bin_seconds)  # [R, nbins] R/s
        if smoothing is not None:
            rates = butterworth_smooth(
                rates, cutoff_per_minute=smoothing, bin_seconds=bin_seconds, order=order
            )
        mean, half = mean_interval(rates, confidence)
        minutes = bin_minutes(rates.shape[1], bin_seconds)
        color = colors[index]
        ax.plot(
            minutes,
            mean,
            color=color,
            linestyle=linestyles[(index // 10) % len(linestyles)],
            linewidth=1.4,
            label=f"{name} (n={rates.shape[0]})",
        )
        if rates.shape[0] > 1:
            ax.fill_between(
                minutes, mean - half, mean + half, color=color, alpha=0.12 if many else 0.2, lw=0
            )
        end = max(end, minutes[-1] + 0.5 * bin_seconds / 60.0)

    ax.set_xlabel("game time since the agent was created [min]")
    ax.set_ylabel("proficiency [R/s]")
    ax.set_xlim(0.0, end)
    if title is not None:
        ax.set_title(title)
    band = f"shaded: {confidence:.0%} interval over runs"
    if smoothing is None:
        smooth = f"raw {bin_seconds:g} s bins"
    else:
        smooth = f"Butterworth low-pass, cutoff {smoothing:g} per game-minute"
    placement = {"loc": "upper left", "bbox_to_anchor": (1.01, 1.0)} if many else {"loc": "best"}
    ax.legend(
        title=f"{smooth}\n{band}",
        title_fontsize="x-small",
        fontsize="x-small" if many else "small",
        frameon=False,
        alignment="left",
        **placement,
    )
    ax.grid(True, color="0.92", linewidth=0.6)
    _save_atomically(fig, path, int(dpi))
    return path


def trial_latency_curve(
    trials: list[np.ndarray], min_share: float = 0.5
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Median, 25th and 75th percentile over runs of the latency of trial 1, 2, ...

    Trial i is kept while at least ``min_share`` of the runs have i trials (later trials are
    left out rather than summarised by the few fastest runs).

    Args:
        trials (list of 1-D arrays): per run, the latency (s) of every trial in order.
        min_share (float): share of runs that must reach a trial for it to be shown, in (0, 1].

    Returns:
        median, q25, q75 (each [n] float64), n the number of trials shown (0 if none).
    """
    if not trials:
        raise ValueError("trials must hold at least one run, got none")
    if not 0 < min_share <= 1:
        raise ValueError(f"min_share must be in (0, 1], got min_share={min_share!r}")
    counts = np.array([len(t) for t in trials])
    need = max(1, int(np.ceil(min_share * len(trials))))
    n = int(np.sort(counts)[::-1][need - 1])
    if n == 0:
        empty = np.zeros(0)
        return empty, empty, empty
    table = np.full((len(trials), n), np.nan)
    for r, t in enumerate(trials):
        table[r, : min(n, len(t))] = np.asarray(t, dtype=np.float64)[:n]
    q25, median, q75 = np.nanpercentile(table, [25, 50, 75], axis=0)
    return median, q25, q75


def plot_escape_latency_by_trial(
    trials_by_arm: Mapping[str, list[np.ndarray]],
    path: str | os.PathLike,
    title: str | None = None,
    timeout_seconds: float | None = None,
    dpi: int = 150,
) -> Path:
    """Escape latency against trial number, one line per arm (as in Morris's experiments).

    The line is the median over runs of trial i's latency (a timed-out trial counts its length),
    the band the interquartile range; trial numbers are on a log axis, since a good learner
    finishes a thousand trials in the time a poor one finishes ten.

    Args:
        trials_by_arm (Mapping[str, list of arrays]): per arm, per run, the latencies in order.
        path (str or PathLike): where to write the PNG.
        title (str, optional): figure title.
        timeout_seconds (float, optional): drawn as a dotted line (the trial timeout).
        dpi (int): resolution.

    Returns:
        Path: the path written.
    """
    if not trials_by_arm:
        raise ValueError("trials_by_arm must name at least one arm, got none")
    path = Path(path)
    figure_cls, canvas_cls, _ = _import_matplotlib()
    fig = figure_cls(figsize=(7.0, 4.2), layout="constrained")
    canvas_cls(fig)
    ax = fig.add_subplot()
    colors = arm_colors(len(trials_by_arm))
    for index, (name, trials) in enumerate(trials_by_arm.items()):
        median, q25, q75 = trial_latency_curve(trials)
        if median.size == 0:
            continue
        number = np.arange(1, median.size + 1)
        ax.plot(number, median, color=colors[index], linewidth=1.3,
                label=f"{name} (n={len(trials)})")
        ax.fill_between(number, q25, q75, color=colors[index], alpha=0.15, lw=0)
    if timeout_seconds is not None:
        ax.axhline(timeout_seconds, color="0.6", linestyle=":", linewidth=0.9)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("trial number")
    ax.set_ylabel("escape latency [s]")
    if title is not None:
        ax.set_title(title)
    ax.legend(title="median over runs; shaded: 25-75 %", title_fontsize="x-small",
              fontsize="small", frameon=False, alignment="left")
    ax.grid(True, color="0.92", linewidth=0.6, which="both")
    _save_atomically(fig, path, int(dpi))
    return path


def plot_profiles_and_curves(
    profiles: Mapping[str, tuple[np.ndarray, Any]],
    curves: Mapping[str, tuple[np.ndarray, Any]],
    counts: Mapping[str, int],
    path: str | os.PathLike[str],
    title: str | None = None,
    *,
    score_name: str = "final R/s",
    segment_minutes: float = 1.0,
    dpi: int = 150,
) -> Path:
    """Performance profiles (left) and sample-efficiency curves (right), one line per arm.

    Args:
        profiles (Mapping[str, (taus [K], band)]): per arm, the thresholds and the share of its
            runs scoring above each, a :class:`~neorl_torch.studies.stats.Band` (value, low,
            high; [K] each).
        curves (Mapping[str, (minutes [M], band)]): per arm, the segment centres (game minutes)
            and the IQM of R/s in each with its band. Arms may be missing (too short a run).
        counts (Mapping[str, int]): runs per arm, for the legend.
        path (str or PathLike): where to write the PNG (atomically).
        title (str, optional): figure title.
        score_name (str): what a run's score is, for the profile's x-axis.
        segment_minutes (float): game minutes per point of the curves, for the caption.
        dpi (int): resolution.

    Returns:
        Path: the path written.
    """
    if not profiles:
        raise ValueError("profiles must name at least one arm, got none")
    path = Path(path)
    figure_cls, canvas_cls, _ = _import_matplotlib()
    names = list(profiles)
    many = len(names) > 6
    fig = figure_cls(figsize=(14.0 if many else 13.0, 4.4), layout="constrained")
    canvas_cls(fig)
    left, right = fig.subplots(1, 2)
    colors = dict(zip(names, arm_colors(len(names)), strict=True))
    linestyles = ("-", "--", "-.", ":")
    alpha = 0.12 if many else 0.2
    for index, name in enumerate(names):
        style = {"color": colors[name], "linestyle": linestyles[(index // 10) % 4],
                 "linewidth": 1.4}
        taus, band = profiles[name]
        # A profile is a step function of tau: each step is a run's score.
        left.plot(taus, band.value, label=f"{name} (n={counts[name]})", drawstyle="steps-post",
                  **style)
        if np.all(np.isfinite(band.low)):
            left.fill_between(taus, band.low, band.high, color=colors[name], alpha=alpha, lw=0,
                              step="post")
        if name in curves:
            minutes, band = curves[name]
            right.plot(minutes, band.value, **style)
            if np.all(np.isfinite(band.low)):
                right.fill_between(minutes, band.low, band.high, color=colors[name],
                                   alpha=alpha, lw=0)
    left.set_xlabel(f"tau: {score_name}")
    left.set_ylabel("share of runs scoring above tau")
    left.set_ylim(-0.02, 1.02)
    left.set_title("performance profile", fontsize="medium")
    right.axhline(0.0, color="0.75", linewidth=0.8, zorder=0)
    right.set_xlabel("game time since the agent was created [min]")
    right.set_ylabel("IQM over runs of R/s")
    right.set_xlim(left=0.0)
    right.set_title(f"sample efficiency (IQM per {segment_minutes:g} game min)",
                    fontsize="medium")
    for ax in (left, right):
        ax.grid(True, color="0.92", linewidth=0.6)
    if title is not None:
        fig.suptitle(title)
    # Right of the curves: inside either panel the legend would hide a band.
    right.legend(*left.get_legend_handles_labels(),
                 title="shaded: 95 % stratified-\nbootstrap interval", title_fontsize="x-small",
                 fontsize="x-small" if many else "small", frameon=False, alignment="left",
                 loc="upper left", bbox_to_anchor=(1.01, 1.0))
    _save_atomically(fig, path, int(dpi))
    return path


__all__ = ["arm_colors", "plot_escape_latency_by_trial", "plot_proficiency",
           "plot_profiles_and_curves", "trial_latency_curve"]
