"""Each logger writes what its reader reads back; in-memory logs replay into any of them."""

import csv

import numpy as np
import pytest

from neorl_torch.config import ConfigError
from neorl_torch.train.logs import (
    LOG_FOLDERS,
    MemoryLogger,
    RunLogger,
    check_logger,
    read_csv_scalars,
)

HPARAMS = {"arm": "neoRL", "seed": 3, "agent": {"alpha": 0.05, "resolutions": [1, 2, 3],
                                                 "backend": "auto", "desire": [1.0, -1.0]}}


def _log(logger):
    logger.hyperparameters(HPARAMS)
    for step in (10, 20, 30):
        logger.scalars({"charts/proficiency": step / 100, "losses/abs_td_error/pc": 0.5,
                        "charts/skipped": float("nan")}, step)
    logger.image("value_map/run0", np.full((20, 30, 3), 128, dtype=np.uint8), 30)
    logger.close()


def _event_accumulator(folder):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    ea = EventAccumulator(str(folder), size_guidance={"scalars": 0, "images": 0})
    ea.Reload()
    return ea


def test_tensorboard_scalars_images_and_hparams_read_back(tmp_path):
    from tensorboard.plugins.hparams.plugin_data_pb2 import HParamsPluginData

    folder = tmp_path / "tb" / "arm" / "0000-0003"
    _log(RunLogger("tensorboard", folder))
    ea = _event_accumulator(folder)
    assert [(e.step, round(e.value, 6)) for e in ea.Scalars("charts/proficiency")] == [
        (10, 0.1), (20, 0.2), (30, 0.3)]
    assert "charts/skipped" not in ea.Tags()["scalars"]
    image = ea.Images("value_map/run0")[0]
    assert (image.width, image.height, image.step) == (30, 20, 30)
    content = ea.PluginTagToContent("hparams")
    start = HParamsPluginData.FromString(content["_hparams_/session_start_info"])
    hp = start.session_start_info.hparams
    assert hp["agent.alpha"].number_value == pytest.approx(0.05)
    assert hp["arm"].string_value == "neoRL"
    assert hp["agent.resolutions"].string_value == "[1, 2, 3]"
    experiment = HParamsPluginData.FromString(content["_hparams_/experiment"]).experiment
    assert "charts/proficiency" in [m.name.tag for m in experiment.metric_infos]
    # No Markdown table any more: the hyperparameters are only in the HParams plugin.
    assert not ea.Tags()["tensors"] or "hyperparameters/text_summary" not in ea.Tags()["tensors"]


def test_csv_scalars_parse_and_images_are_files(tmp_path):
    folder = tmp_path / "csv_logs" / "run"
    _log(RunLogger("csv", folder))
    with (folder / "scalars" / "charts" / "proficiency.csv").open(newline="") as handle:
        rows = list(csv.reader(handle))
    assert [(int(s), float(v)) for s, v in rows] == [(10, 0.1), (20, 0.2), (30, 0.3)]
    assert set(read_csv_scalars(folder)) == {"charts/proficiency", "losses/abs_td_error/pc"}
    assert (folder / "images" / "value_map" / "run0" / "step_000000030.png").is_file()
    assert "agent.alpha: 0.05" in (folder / "texts" / "hparams0.txt").read_text()
    # Resuming at step 20 drops what the interrupted run logged from there on.
    resumed = RunLogger("csv", folder, purge_step=20)
    resumed.scalars({"charts/proficiency": 9.0}, 20)
    resumed.close()
    assert read_csv_scalars(folder)["charts/proficiency"] == [(10, 0.1), (20, 9.0)]


@pytest.fixture
def offline_wandb(tmp_path, monkeypatch):
    """wandb, offline, writing nothing outside tmp_path (skipped where it is not installed)."""
    pytest.importorskip("wandb", reason="wandb is not installed (the wandb extra is optional)")
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_DIR", str(tmp_path / "wandb-dir"))
    monkeypatch.setenv("WANDB_SILENT", "true")
    monkeypatch.setenv("WANDB_DISABLE_GIT", "true")


def test_wandb_logs_offline_and_reads_back(tmp_path, offline_wandb):
    from neorl_torch.train.logs import read_wandb_scalars

    folder = tmp_path / "wandb" / "run"
    _log(RunLogger("wandb", folder))
    scalars = read_wandb_scalars(folder)
    assert set(scalars) == {"charts/proficiency", "losses/abs_td_error/pc"}
    assert [(s, round(v, 6)) for s, v in scalars["charts/proficiency"]] == [
        (10, 0.1), (20, 0.2), (30, 0.3)]
    assert [s for s, _ in scalars["losses/abs_td_error/pc"]] == [10, 20, 30]


def test_train_with_wandb_logs_what_csv_logs(tmp_path, offline_wandb):
    """A tiny ``train`` with ``logger: wandb`` (offline) logs the same scalars as with csv."""
    from neorl_torch.cli import main
    from neorl_torch.train.logs import read_wandb_scalars

    logged = {}
    for logger in ("csv", "wandb"):
        config = tmp_path / f"{logger}.yaml"
        config.write_text(f"name: tiny\nruns: 2\nminutes: 0.05\nseed: 1\nlogger: {logger}\n"
                          "agent: {resolutions: [1, 3]}\n")
        out = tmp_path / logger
        assert main(["train", "--config", str(config), "--out", str(out), "--no-progress"]) == 0
        read = read_csv_scalars if logger == "csv" else read_wandb_scalars
        logged[logger] = {tag: [(s, round(v, 6)) for s, v in values]
                          for tag, values in read(out / LOG_FOLDERS[logger]).items()
                          if not tag.startswith("time/")}  # wall-clock rates differ
    assert "charts/proficiency" in logged["wandb"]
    assert [s for s, _ in logged["wandb"]["charts/proficiency"]] == list(range(10, 151, 10))
    assert logged["wandb"] == logged["csv"]


def test_memory_logs_replay_into_a_real_logger(tmp_path):
    import pickle

    memory = MemoryLogger()
    _log(memory)
    memory = pickle.loads(pickle.dumps(memory))  # what a worker would hand back
    folder = tmp_path / "tb"
    target = RunLogger("tensorboard", folder)
    memory.replay(target)
    target.close()
    ea = _event_accumulator(folder)
    assert len(ea.Scalars("charts/proficiency")) == 3 and ea.Images("value_map/run0")
    assert "_hparams_/session_start_info" in ea.PluginTagToContent("hparams")


def test_unknown_logger_is_refused():
    allowed = r"logger must be one of \['tensorboard', 'csv', 'wandb'\]"
    with pytest.raises(ConfigError, match=allowed):
        check_logger("mlflow")


def test_a_chunk_can_keep_its_logs_in_memory_for_the_driver(tmp_path):
    from neorl_torch.studies.arms import run_chunk
    from neorl_torch.train.chunks import ChunkRequest

    for kind, params in (("linear-q", {}), ("neorl", {"agent": {"resolutions": [1, 3]}})):
        request = ChunkRequest(arm=kind, kind=kind, params=params, run_ids=[0, 1], seed=1,
                               minutes=0.02, keep_logs=True)
        result = run_chunk(request)
        kinds = [record[0] for record in result.logs]
        assert kinds[0] == "hparams" and kinds.count("scalars") == 6, kind
        folder = tmp_path / kind
        target = RunLogger("csv", folder)
        replay = MemoryLogger()
        replay.records = result.logs
        replay.replay(target)
        target.close()
        assert [s for s, _ in read_csv_scalars(folder)["charts/proficiency"]] == list(
            range(10, 61, 10))
