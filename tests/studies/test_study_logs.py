"""A study's logs, read back through TensorBoard's own reader: one run per study run, one per arm.

The layout must not depend on the chunking or the workers, the proficiency must be a curve in
game seconds, a run done again must leave one series, and the HParams rows compare arms.
"""

import json
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from neorl_torch.config import ConfigError
from neorl_torch.studies.runner import run_study
from neorl_torch.studies.runs import run_path
from neorl_torch.studies.spec import load_study
from neorl_torch.studies.study_logs import (
    CHART_TAGS,
    ChunkLogs,
    RunData,
    chunk_logs,
    interquartile_mean,
    lag1_autocorrelation,
    read_series,
    sliding_rate,
    write_run_log,
)
from neorl_torch.train.logs import read_csv_scalars

ARMS = {
    "linear Q": "{name: linear Q, kind: linear-q}",
    "random": "{name: random, kind: random}",
    "neoRL": "{name: neoRL, kind: neorl, params: {agent: {modalities: [pc, ovc], "
             "resolutions: [3, 5]}}}",
}


def _study(tmp_path: Path, names, runs=2, minutes=0.5, chunk_runs=0, extra=""):
    path = tmp_path / f"s{len(list(tmp_path.glob('s*.yaml')))}.yaml"
    path.write_text(f"name: s\nruns: {runs}\nminutes: {minutes}\nseed: 99\n"
                    f"chunk_runs: {chunk_runs}\n{extra}arms:\n"
                    + "".join(f"  - {ARMS[name]}\n" for name in names))
    return load_study(path)


def _multiplexer(logdir: Path):
    """TensorBoard's reader of a log folder, as ``tensorboard --logdir`` reads it."""
    from tensorboard.backend.event_processing.event_multiplexer import EventMultiplexer

    multiplexer = EventMultiplexer(size_guidance={"scalars": 0, "images": 0, "tensors": 0})
    multiplexer.AddRunsFromDirectory(str(logdir))
    multiplexer.Reload()
    return multiplexer


def _scalars(multiplexer, run: str, prefix: str = "charts/") -> dict:
    tags = multiplexer.Runs()[run]["scalars"]
    return {tag: [(e.step, round(e.value, 6)) for e in multiplexer.Scalars(run, tag)]
            for tag in tags if tag.startswith(prefix)}


# ---------------------------------------------------------------------- units
def test_sliding_rate_by_hand():
    # Intervals of 0.5 s, a window of 2 s: the point at t sums the intervals in (t - 2, t],
    # from the first whole window (t = 2) on.
    counts = np.array([[1, 0, 2, 0, 0, 4, 1, 1]], float)  # 4 s of game time
    seconds, rates = sliding_rate(counts, 0.5, 2.0)
    assert seconds.tolist() == [2, 3, 4]
    # t=2: (1+0+2+0) / 2 s; t=3: (2+0+0+4) / 2; t=4: (0+4+1+1) / 2.
    assert rates[0].tolist() == [1.5, 3.0, 3.0]


def test_sliding_rate_of_batches_longer_than_a_second_and_a_window_longer_than_the_run():
    counts = np.array([[3, 3, 0, 6]], float)  # 1.5 s batches, 6 s
    seconds, rates = sliding_rate(counts, 1.5, 30.0)
    # The window is the whole run (6 s): one point, 12 catches in 6 s.
    assert seconds.tolist() == [6] and rates[0].tolist() == [2.0]
    seconds, rates = sliding_rate(counts, 1.5, 2.0)
    # A point takes the batches that end in (t - 2, t] (batches end at 1.5, 3, 4.5, 6 s):
    # t=2: batch 1 (3 in 1.5 s); t=3: batches 1-2 (6 in 3 s); t=4: batch 2 (3 in 1.5 s);
    # t=5: batch 3 (0); t=6: batches 3-4 (6 in 3 s).
    assert seconds.tolist() == [2, 3, 4, 5, 6]
    assert rates[0].tolist() == [2.0, 2.0, 2.0, 0.0, 2.0]


def test_chunk_logs_average_into_game_seconds_and_route_images_by_run():
    image = np.zeros((4, 4, 3), np.uint8)
    records = [("hparams", {}, ()),
               ("scalars", {"charts/proficiency": 9.0, "losses/x": 1.0}, 10),   # 0.2 s at 50/s
               ("scalars", {"losses/x": 3.0, "charts/epsilon": float("nan")}, 50),  # 1.0 s
               ("scalars", {"losses/x": 5.0}, 60),                              # 1.2 s
               ("image", "value_map/run3", image, 100), ("image", "value_map/run13", image, 100)]
    logs = chunk_logs(records, 3, 50)
    assert logs.seconds.tolist() == [1, 2]
    assert logs.values["losses/x"].tolist() == [2.0, 5.0]
    assert set(logs.values) == {"losses/x"}  # the chart tags come from the run file
    assert [(tag, second) for tag, second, _ in logs.images] == [("value_map", 2)]


def test_the_learners_reward_rate_is_windowed_like_the_charts_and_its_losses_are_not():
    alternating = np.tile([0.0, 1.0], 5)  # seconds 1..10
    logs = ChunkLogs(np.arange(1, 11), {"charts/learner_reward_per_s": alternating,
                                        "losses/x": alternating})
    seconds, values = logs.shown(4.0)
    assert seconds.tolist() == list(range(1, 11))
    # From the first whole 4 s window (t = 4) on, two of every four seconds hold 1 R/s.
    np.testing.assert_array_equal(values["charts/learner_reward_per_s"],
                                  [np.nan] * 3 + [0.5] * 7)
    np.testing.assert_array_equal(values["losses/x"], alternating)


def test_interquartile_mean_by_hand():
    # Sorted 1..8: the middle 50 % is 3, 4, 5, 6.
    assert interquartile_mean([8, 1, 7, 2, 6, 3, 5, 4]) == pytest.approx(4.5)
    assert interquartile_mean([0, 0, 1, 1, 1, 1, 100, -100]) == pytest.approx(0.75)


def test_a_rewritten_run_log_replaces_the_folder_whole(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    data = RunData.as_stored(np.tile([0.0, 1.0], 75), np.ones(15, int), np.zeros(15, int))
    for _ in range(3):
        write_run_log(tmp_path, "tensorboard", 4.0, "arm", 2, data,
                      ChunkLogs(np.array([1, 2]), {"losses/x": np.array([1.0, 2.0])}))
    folder = tmp_path / "tb" / "arm" / "run_0002"
    assert len(list(folder.glob("events.out.tfevents.*"))) == 1
    assert not (tmp_path / ".logs-tmp").exists()
    events = EventAccumulator(str(folder), size_guidance={"scalars": 0})
    events.Reload()
    steps = [e.step for e in events.Scalars("charts/proficiency")]
    assert steps == list(range(4, 31))
    # 1 reward every 0.4 s: 10 in the last 4 s, 2.5 R/s; 2 s batches of 1 green: 0.5 per s.
    assert events.Scalars("charts/proficiency")[-1].value == pytest.approx(2.5)
    assert events.Scalars("charts/green_per_s")[-1].value == pytest.approx(0.5)
    meta, logs = read_series(folder)
    assert meta["source"] == data.digest() and meta["window_seconds"] == 4.0
    assert logs.values["losses/x"].tolist() == [1.0, 2.0]


def test_log_window_is_checked(tmp_path):
    for bad in ("0", "0.1", "-5", ".inf", "'30'", "true"):
        with pytest.raises(ConfigError, match="log_window_seconds must be a number"):
            _study(tmp_path, ["random"], extra=f"log_window_seconds: {bad}\n")


# ---------------------------------------------------------------------- a tiny study
@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """linear Q and random, 3 runs x 1.5 game minutes, chunks of 3, one worker."""
    tmp = tmp_path_factory.mktemp("reference")
    study = _study(tmp, ["linear Q", "random"], runs=3, minutes=1.5, chunk_runs=3)
    rows = run_study(study, tmp / "out", workers=1, progress=False)
    return study, tmp / "out", rows


RUNS = {f"{arm}/{name}" for arm in ("linear-Q", "random")
        for name in ("run_0000", "run_0001", "run_0002", "mean")} | {"study"}


def test_one_tensorboard_run_per_study_run_and_per_arm(reference):
    _, out, rows = reference
    multiplexer = _multiplexer(out / "tb")
    assert set(multiplexer.Runs()) == RUNS
    for run in ("linear-Q/run_0001", "random/run_0002"):
        tags = set(multiplexer.Runs()[run]["scalars"])
        assert {"charts/proficiency", "charts/green_per_s", "charts/red_per_s"} <= tags
    assert any(t.startswith("losses/") for t in multiplexer.Runs()["linear-Q/run_0000"]["scalars"])
    mean = set(multiplexer.Runs()["linear-Q/mean"]["scalars"])
    assert {"charts/proficiency", "charts/proficiency_low95", "charts/proficiency_high95",
            "charts/proficiency_smoothed", "hparams/final_proficiency",
            "hparams/iqm_final_proficiency"} <= mean
    # Time to 90 % is there where the arm reaches it (NaN, an empty cell, where it does not).
    assert ("hparams/minutes_to_90" in mean) == bool(np.isfinite(rows[0]["minutes_to_90"]))


def test_proficiency_is_a_curve_in_game_seconds_from_the_run_file(reference):
    study, out, _ = reference
    multiplexer = _multiplexer(out / "tb")
    arm = study.arms[0]
    for run in range(3):
        points = multiplexer.Scalars(f"linear-Q/run_{run:04d}", "charts/proficiency")
        # 1.5 game minutes, x in game seconds, from the first whole 30 s window on.
        assert [p.step for p in points] == list(range(30, 91))
        with np.load(run_path(out, arm, run)) as data:
            bins = data["rewards"].astype(np.float64)
        # The point at 45 s: the bins ending in (15 s, 45 s] over 30 s (window 30 s default).
        assert points[15].value == pytest.approx(bins[75:225].sum() / 30.0, rel=1e-5)
        values = np.array([p.value for p in points])
        assert lag1_autocorrelation(values) > 0.9
        assert abs(lag1_autocorrelation(bins)) < 0.5  # the raw bins are noise
    # The mean run: the mean of the runs' points, inside its band.
    runs = np.array([[p.value for p in multiplexer.Scalars(f"linear-Q/run_{r:04d}",
                                                            "charts/proficiency")]
                     for r in range(3)])
    mean = [p.value for p in multiplexer.Scalars("linear-Q/mean", "charts/proficiency")]
    np.testing.assert_allclose(mean, runs.mean(axis=0), rtol=1e-5, atol=1e-6)
    low = [p.value for p in multiplexer.Scalars("linear-Q/mean", "charts/proficiency_low95")]
    high = [p.value for p in multiplexer.Scalars("linear-Q/mean", "charts/proficiency_high95")]
    half = stats.t.ppf(0.975, 2) * runs.std(axis=0, ddof=1) / np.sqrt(3)
    np.testing.assert_allclose(high, runs.mean(axis=0) + half, rtol=1e-4, atol=1e-5)
    assert np.all(np.array(low) <= np.array(mean) + 1e-6)


def test_the_same_runs_whatever_the_chunks_and_workers(reference, tmp_path):
    _, out, _ = reference
    want = _multiplexer(out / "tb")
    for workers, chunk_runs in ((1, 1), (2, 2)):
        other = _study(tmp_path, ["linear Q", "random"], runs=3, minutes=1.5,
                       chunk_runs=chunk_runs)
        folder = tmp_path / f"out-{workers}-{chunk_runs}"
        run_study(other, folder, workers=workers, progress=False)
        got = _multiplexer(folder / "tb")
        assert set(got.Runs()) == RUNS
        for run in sorted(RUNS - {"study"}):
            # The curves of the run files; the learner's figures are its chunk's means.
            charts = {tag: points for tag, points in _scalars(want, run).items()
                      if tag in CHART_TAGS or tag.startswith("charts/proficiency_")}
            assert len(charts) >= 3
            assert {t: p for t, p in _scalars(got, run).items() if t in charts} == charts, (
                workers, chunk_runs, run)


def test_hparams_one_row_per_arm_with_its_final_proficiency_iqm_and_time_to_90(reference):
    from tensorboard.plugins.hparams.plugin_data_pb2 import HParamsPluginData

    study, out, rows = reference
    multiplexer = _multiplexer(out / "tb")
    sessions = [run for run in multiplexer.Runs()
                if "_hparams_/session_start_info" in
                multiplexer.PluginRunToTagToContent("hparams").get(run, {})]
    assert sorted(sessions) == ["linear-Q/mean", "random/mean"]
    content = multiplexer.PluginRunToTagToContent("hparams")
    experiments = [run for run, tags in content.items() if "_hparams_/experiment" in tags]
    assert experiments == ["study"]
    experiment = HParamsPluginData.FromString(
        content["study"]["_hparams_/experiment"]).experiment
    assert {m.name.tag for m in experiment.metric_infos} == {
        "hparams/final_proficiency", "hparams/iqm_final_proficiency", "hparams/minutes_to_90"}
    assert {"arm", "kind", "runs", "minutes"} <= {h.name for h in experiment.hparam_infos}
    for row, arm in zip(rows, study.arms, strict=True):
        start = HParamsPluginData.FromString(
            content[f"{arm.slug}/mean"]["_hparams_/session_start_info"]).session_start_info
        assert start.hparams["arm"].string_value == arm.name
        assert start.hparams["kind"].string_value == arm.kind
        final = multiplexer.Scalars(f"{arm.slug}/mean", "hparams/final_proficiency")
        assert [e.value for e in final] == [pytest.approx(row["final_proficiency"], rel=1e-5)]
        per_run = []
        for run in range(3):
            with np.load(run_path(out, arm, run)) as data:
                per_run.append(data["rewards"][-45:].sum() / 9.0)  # last 10 %: 45 bins, 9 s
        iqm = multiplexer.Scalars(f"{arm.slug}/mean", "hparams/iqm_final_proficiency")
        assert iqm[0].value == pytest.approx(stats.trim_mean(per_run, 0.25), rel=1e-4)


def test_the_study_figure_is_an_image(reference):
    _, out, _ = reference
    multiplexer = _multiplexer(out / "tb")
    assert multiplexer.Runs()["study"]["images"] == ["figures/proficiency"]
    image = multiplexer.Images("study", "figures/proficiency")[0]
    assert image.width > 500 and image.height > 300


def test_csv_logs_one_folder_per_run_and_per_arm(reference, tmp_path):
    _, out, _ = reference
    other = _study(tmp_path, ["linear Q", "random"], runs=3, minutes=1.5, chunk_runs=2,
                   extra="logger: csv\n")
    folder = tmp_path / "out"
    run_study(other, folder, workers=1, progress=False)
    assert not (folder / "tb").exists()
    names = {p.parent.relative_to(folder / "csv_logs").as_posix()
             for p in (folder / "csv_logs").rglob("scalars")}
    assert names == RUNS
    want = _multiplexer(out / "tb")
    for run in ("linear-Q/run_0002", "random/mean"):
        got = read_csv_scalars(folder / "csv_logs" / run)
        assert {tag: [(s, round(v, 5)) for s, v in values] for tag, values in got.items()
                if tag in CHART_TAGS} == {
            tag: [(s, round(v, 5)) for s, v in values]
            for tag, values in _scalars(want, run).items() if tag in CHART_TAGS}
    assert (folder / "csv_logs" / "study" / "images" / "figures" / "proficiency").is_dir()


# ---------------------------------------------------------------------- redo and resume
def test_a_redone_run_leaves_exactly_one_series_and_the_learners_figures(tmp_path):
    study = _study(tmp_path, ["neoRL", "random"], runs=2, minutes=0.5, chunk_runs=2)
    out = tmp_path / "out"
    run_study(study, out, workers=1, progress=False)
    before = _multiplexer(out / "tb")
    neo = "neoRL/run_0001"
    assert {"value_map"} == set(before.Runs()[neo]["images"])
    assert any(t.startswith("losses/abs_td_error/") for t in before.Runs()[neo]["scalars"])
    # Damage run 1's file: the rerun redoes it alone, in a chunk of its own.
    run_path(out, study.arms[0], 1).write_bytes(b"damaged")
    (out / "tb" / "random" / "run_0000").rename(out / "lost")  # as if killed before its logs
    run_study(study, out, workers=1, progress=False)
    after = _multiplexer(out / "tb")
    assert set(after.Runs()) == set(before.Runs())
    for run in (neo, "random/run_0000"):
        assert len(list((out / "tb" / run).glob("events.out.tfevents.*"))) == 1
        for tag, points in _scalars(after, run, prefix="").items():
            steps = [s for s, _ in points]
            assert steps == sorted(set(steps)), (run, tag)  # one series: no step twice
        assert _scalars(after, run) == _scalars(before, run)
    assert {"value_map"} == set(after.Runs()[neo]["images"])
    assert not (out / ".logs-tmp").exists()


def test_a_resumed_chunk_keeps_the_learners_figures_from_before(tmp_path):
    """A neoRL chunk killed and resumed from its checkpoint logs every batch once."""
    from neorl_torch.agent.config import AgentConfig
    from neorl_torch.train.config import TrainConfig
    from neorl_torch.train.trainer import NeoRLTrainer

    def config():
        return TrainConfig(name="t", runs=2, minutes=0.1, seed=4, checkpoint_every_seconds=0,
                           value_map_every_minutes=0.0,
                           agent=AgentConfig(modalities=["pc", "ovc"], resolutions=[3, 5]))

    def records(trainer):
        return [(step, {k: v for k, v in metrics.items() if not k.startswith("time/")})
                for kind, metrics, step in trainer.recorder.memory.records if kind == "scalars"]

    whole = NeoRLTrainer(config(), tmp_path / "whole", keep_logs=True)
    whole.train()

    class Killed(Exception):
        pass

    def kill(trainer, step):
        if step >= 150:
            raise Killed

    first = NeoRLTrainer(config(), tmp_path / "cut", keep_logs=True, on_phase=kill)
    with pytest.raises(Killed):
        first.train()
    resumed = NeoRLTrainer(config(), tmp_path / "cut", keep_logs=True)
    resumed.train()
    steps = [step for step, _ in records(resumed)]
    assert steps == sorted(set(steps)) and steps[0] == 10
    assert json.dumps(records(resumed)) == json.dumps(records(whole))


def test_wandb_logs_one_offline_run_per_study_run_and_per_arm(tmp_path, monkeypatch):
    pytest.importorskip("wandb", reason="wandb is not installed (the wandb extra is optional)")
    from neorl_torch.train.logs import read_wandb_scalars

    for name, value in (("WANDB_MODE", "offline"), ("WANDB_DIR", str(tmp_path / "wandb-dir")),
                        ("WANDB_SILENT", "true"), ("WANDB_DISABLE_GIT", "true")):
        monkeypatch.setenv(name, value)
    study = _study(tmp_path, ["random"], runs=2, minutes=0.5,
                   extra="logger: wandb\nlog_window_seconds: 10\n")
    out = tmp_path / "out"
    run_study(study, out, workers=1, progress=False)
    runs = []
    for run in (0, 1):
        scalars = read_wandb_scalars(out / "wandb" / "random" / f"run_{run:04d}")
        with np.load(run_path(out, study.arms[0], run)) as data:
            bins = data["rewards"].astype(np.float64)
        points = scalars["charts/proficiency"]
        assert [s for s, _ in points] == list(range(10, 31))
        # The point at 20 s: the bins ending in (10 s, 20 s], over 10 s.
        assert points[10][1] == pytest.approx(bins[50:100].sum() / 10.0, rel=1e-5)
        runs.append([v for _, v in points])
    mean = read_wandb_scalars(out / "wandb" / "random" / "mean")
    np.testing.assert_allclose([v for _, v in mean["charts/proficiency"]],
                               np.mean(runs, axis=0), rtol=1e-5, atol=1e-6)
    assert "hparams/final_proficiency" in mean


def test_a_file_where_the_logs_go_is_refused_before_any_chunk(tmp_path):
    study = _study(tmp_path, ["random"], runs=1, minutes=0.1)
    out = tmp_path / "out"
    out.mkdir()
    (out / "tb").write_text("not a folder")
    with pytest.raises(ConfigError, match=r"tb is a file, where the study keeps a folder of "
                                          r"its tb/; move it away"):
        run_study(study, out, workers=1, progress=False)
    assert not (out / "runs").exists()


def test_maze_logs_escape_latency_by_trial_and_its_figure(tmp_path):
    config = tmp_path / "maze.yaml"
    config.write_text("name: m\ntask: watermaze\nruns: 2\nminutes: 0.1\n"
                      "arms:\n  - {name: R, kind: random}\n  - {name: C, kind: chase}\n")
    study = load_study(config)
    out = tmp_path / "out"
    run_study(study, out, workers=1, progress=False)
    multiplexer = _multiplexer(out / "tb")
    assert sorted(multiplexer.Runs()["study"]["images"]) == [
        "figures/escape_latency", "figures/proficiency"]
    trials = json.loads(str(np.load(run_path(out, study.arms[1], 0))["meta"]))["trials"]
    points = multiplexer.Scalars("C/run_0000", "trials/escape_latency_s")
    assert [p.step for p in points] == list(range(1, len(trials) + 1))  # x: the trial number
    np.testing.assert_allclose([p.value for p in points], trials, rtol=1e-6)
    # 6 game seconds, shorter than the 30 s window: one point, the whole run.
    assert [p.step for p in multiplexer.Scalars("C/run_0000", "charts/proficiency")] == [6]


def test_every_arm_of_a_grid_is_an_hparams_row_with_its_values(tmp_path):
    from tensorboard.plugins.hparams.plugin_data_pb2 import HParamsPluginData

    path = tmp_path / "grid.yaml"
    path.write_text("name: g\nruns: 2\nminutes: 0.2\nseed: 5\narms:\n"
                    "  - name: LQ\n    kind: linear-q\n    grid: {alpha: [0.1, 0.4], "
                    "share_ovc: [true, false]}\n")
    study = load_study(path)
    out = tmp_path / "out"
    run_study(study, out, workers=1, progress=False)
    content = _multiplexer(out / "tb").PluginRunToTagToContent("hparams")
    rows = {}
    for arm in study.arms:
        start = HParamsPluginData.FromString(
            content[f"{arm.slug}/mean"]["_hparams_/session_start_info"]).session_start_info
        rows[start.hparams["arm"].string_value] = (
            start.hparams["grid"].string_value, start.hparams["alpha"].number_value,
            start.hparams["share_ovc"].string_value)
    assert rows == {
        "LQ alpha=0.1 share_ovc=true": ("LQ", 0.1, "true"),
        "LQ alpha=0.1 share_ovc=false": ("LQ", 0.1, "false"),
        "LQ alpha=0.4 share_ovc=true": ("LQ", 0.4, "true"),
        "LQ alpha=0.4 share_ovc=false": ("LQ", 0.4, "false"),
    }


def test_a_neorl_chunk_maps_its_first_runs_five_times_whatever_the_length():
    from neorl_torch.studies.arms import run_chunk
    from neorl_torch.train.chunks import ChunkRequest

    request = ChunkRequest(arm="neo", kind="neorl", params={"agent": {"resolutions": [3]}},
                           run_ids=[2, 4], seed=1, minutes=1.3, keep_logs=True)
    images = [(tag, step) for kind, tag, _, step in
              (r for r in run_chunk(request).logs if r[0] == "image")]
    # 1.3 game minutes = 3,900 steps: a map every 780 steps, the last at the end (where five
    # times 1.3 / 5 minutes comes to 3,900.0000000000005 steps); run 4 is past the first three
    # runs (0-2) and gets none.
    assert images == [("value_map/run2", step) for step in (780, 1560, 2340, 3120, 3900)]
