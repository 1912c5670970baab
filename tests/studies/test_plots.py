"""Tests for neorl_torch.studies.plots: the proficiency figure is a valid PNG written atomically."""

import os
import re

import numpy as np
import pytest

from neorl_torch.studies.plots import arm_colors, plot_proficiency

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _binned(num_runs, nbins=600, seed=0, rate=0.5, bin_seconds=0.2):
    rng = np.random.default_rng(seed)
    return rng.poisson(rate * bin_seconds, size=(num_runs, nbins)).astype(float)


def _assert_valid_png(path):
    assert path.is_file()
    assert path.stat().st_size > 1000
    with open(path, "rb") as handle:
        assert handle.read(8) == PNG_SIGNATURE


def test_plot_writes_a_valid_png_and_returns_its_path(tmp_path):
    target = tmp_path / "proficiency.png"
    written = plot_proficiency({"PC+OVC": _binned(4)}, 0.2, target, title="E2")
    assert written == target
    _assert_valid_png(target)


def test_plot_leaves_no_temporary_files(tmp_path):
    target = tmp_path / "figure.png"
    plot_proficiency({"PC": _binned(3)}, 0.2, target)
    plot_proficiency({"PC": _binned(3, seed=1)}, 0.2, target)  # overwrite in place
    assert sorted(os.listdir(tmp_path)) == ["figure.png"]


def test_plot_creates_a_missing_folder(tmp_path):
    target = tmp_path / "study" / "figures" / "p.png"
    _assert_valid_png(plot_proficiency({"OVC": _binned(2)}, 0.2, str(target)))


def test_plot_with_one_run_draws_no_interval(tmp_path):
    target = tmp_path / "single.png"
    _assert_valid_png(plot_proficiency({"PC": _binned(1)}, 0.2, target))


def test_plot_with_twelve_arms_of_different_lengths_and_runs(tmp_path):
    curves = {f"N{k}": _binned(1 + k % 4, nbins=300 + 20 * k, seed=k) for k in range(12)}
    target = tmp_path / "many.png"
    _assert_valid_png(plot_proficiency(curves, 0.2, target, smoothing=None))


def test_arm_colors_are_distinct_for_twelve_arms():
    colors = arm_colors(12)
    assert len(set(colors)) == 12


def test_plot_with_no_arms_raises(tmp_path):
    with pytest.raises(ValueError, match=re.escape("curves must be a non-empty mapping")):
        plot_proficiency({}, 0.2, tmp_path / "x.png")


def test_plot_with_one_dimensional_arm_raises_and_writes_nothing(tmp_path):
    message = (
        "curves['PC'] must be a 2-D array [R, nbins] of binned rewards with at least one run and "
        "one bin, got shape (10,)"
    )
    with pytest.raises(ValueError, match=re.escape(message)):
        plot_proficiency({"PC": np.ones(10)}, 0.2, tmp_path / "x.png")
    assert os.listdir(tmp_path) == []


def test_plot_failing_mid_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    target = tmp_path / "p.png"
    target.write_bytes(b"old figure")

    def broken_savefig(self, *args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(Figure, "savefig", broken_savefig)
    with pytest.raises(RuntimeError, match="disk full"):
        plot_proficiency({"PC": _binned(2)}, 0.2, target)
    assert target.read_bytes() == b"old figure"
    assert os.listdir(tmp_path) == ["p.png"]
