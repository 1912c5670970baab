"""The Ray backend on a real local Ray instance (one per module): same run files, faults."""

import os
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from neorl_torch.config import ConfigError
from neorl_torch.studies import arms
from neorl_torch.studies.ray_backend import RayOptions, import_ray
from neorl_torch.studies.runner import run_study
from neorl_torch.studies.runs import run_path
from neorl_torch.studies.spec import load_study

ray = import_ray()

ARMS = {
    "neoRL": "{name: neoRL, kind: neorl, params: {agent: {modalities: [pc, ovc]}}}",
    "linear Q": "{name: linear Q, kind: linear-q}",
    "random": "{name: random, kind: random}",
    "chase": "{name: chase, kind: chase}",
}


def _config(tmp_path: Path, names, minutes=0.2, extra_arms=(), logger="tensorboard"):
    path = tmp_path / f"s{len(list(tmp_path.iterdir()))}.yaml"
    lines = [ARMS[name] for name in names] + list(extra_arms)
    path.write_text(f"name: s\nruns: 2\nminutes: {minutes}\nseed: 3\nchunk_runs: 2\n"
                    f"logger: {logger}\narms:\n" + "".join(f"  - {line}\n" for line in lines))
    return load_study(path)


#: The example arm kind from outside the package (issue 26), importable on the workers.
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """One local Ray instance (2 CPUs) for the whole module; studies use it, not a new one.

    Its workers get ``examples/`` on their PYTHONPATH (the environment at ``ray.init``), as a
    cluster's workers would get a package with an outside arm kind.
    """
    saved = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join([str(EXAMPLES), *([saved] if saved else [])])
    try:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
                 _temp_dir=str(tmp_path_factory.mktemp("ray")))
    finally:
        if saved is None:
            del os.environ["PYTHONPATH"]
        else:
            os.environ["PYTHONPATH"] = saved
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The four kinds run by the local backend (in this process)."""
    tmp = tmp_path_factory.mktemp("local")
    study = _config(tmp, list(ARMS))
    run_study(study, tmp / "out", workers=1, progress=False)
    return study, tmp / "out"


def _same_runs(study, out, ref_study, ref_out, names):
    for name in names:
        arm = next(a for a in study.arms if a.name == name)
        ref_arm = next(a for a in ref_study.arms if a.name == name)
        for run in range(2):
            with np.load(run_path(out, arm, run)) as got, \
                    np.load(run_path(ref_out, ref_arm, run)) as want:
                for key in ("rewards", "green", "red"):
                    np.testing.assert_array_equal(got[key], want[key], err_msg=f"{name} {key}")


def _events(folder: Path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    files = list(folder.glob("events.out.tfevents.*"))
    assert len(files) == 1, files
    events = EventAccumulator(str(files[0]))
    events.Reload()
    return events


#: Tags from the run files (the same bits on either backend; the learner's figures differ in
#: agent-steps per second only, which is left out).
def _scalars(folder: Path) -> dict[str, list[tuple[int, float]]]:
    events = _events(folder)
    return {tag: [(e.step, e.value) for e in events.Scalars(tag)]
            for tag in events.Tags()["scalars"] if not tag.startswith("time/")}


def test_ray_study_writes_the_local_backends_run_files_and_logs(cluster, reference, tmp_path):
    ref_study, ref_out = reference
    study = _config(tmp_path, list(ARMS))
    rows = run_study(study, tmp_path / "out", progress=False, ray=RayOptions())
    assert [row["runs"] for row in rows] == [2, 2, 2, 2]
    _same_runs(study, tmp_path / "out", ref_study, ref_out, ARMS)
    # The logs came back from the workers: the same scalars, under tb/<arm>/run_0000 and mean.
    for arm in study.arms:
        for run in ("run_0000", "run_0001", "mean"):
            got = _scalars(tmp_path / "out" / "tb" / arm.slug / run)
            want = _scalars(ref_out / "tb" / arm.slug / run)
            assert "charts/proficiency" in got
            assert got == want, (arm.name, run)
        hparams = _events(tmp_path / "out" / "tb" / arm.slug / "mean")
        assert "_hparams_/session_start_info" in hparams.PluginTagToContent("hparams")
    maps = _events(tmp_path / "out" / "tb" / "neoRL" / "run_0001").Tags()["images"]
    assert maps == ["value_map"]
    assert not (tmp_path / "out" / "work").exists()  # no checkpoints on the driver's disk


def test_ray_chunks_log_with_the_studys_logger_on_the_driver(cluster, reference, tmp_path):
    """The workers keep their logs in memory; the driver writes them with the study's logger
    (here CSV): the same scalars as the local backend's TensorBoard logs."""
    from neorl_torch.train.logs import read_csv_scalars

    _, ref_out = reference
    study = _config(tmp_path, ["linear Q"], logger="csv")
    run_study(study, tmp_path / "out", progress=False, ray=RayOptions())
    for run in ("run_0001", "mean"):
        got = read_csv_scalars(tmp_path / "out" / "csv_logs" / "linear-Q" / run)
        want = _scalars(ref_out / "tb" / "linear-Q" / run)
        assert {tag: [(s, round(v, 5)) for s, v in values] for tag, values in got.items()
                if not tag.startswith("time/")} == {
            tag: [(s, round(v, 5)) for s, v in values] for tag, values in want.items()}
    assert not (tmp_path / "out" / "tb").exists()


def test_an_outside_kind_runs_on_ray_as_locally(cluster, tmp_path, monkeypatch):
    """Issue 26: a kind by import path runs on the workers, where its module imports."""
    monkeypatch.syspath_prepend(str(EXAMPLES))
    study = _config(tmp_path, [], extra_arms=['{name: sector Q, kind: "my_arm:SectorQ"}'])
    run_study(study, tmp_path / "ray", progress=False, ray=RayOptions())
    run_study(study, tmp_path / "local", workers=1, progress=False)
    _same_runs(study, tmp_path / "ray", study, tmp_path / "local", ["sector Q"])
    for run in ("run_0000", "run_0001", "mean"):  # one log run per study run and per arm
        logged = _scalars(tmp_path / "ray" / "tb" / "sector-Q" / run)
        assert logged == _scalars(tmp_path / "local" / "tb" / "sector-Q" / run)
        assert logged["charts/proficiency"]


def _descendants(pid: int) -> list[int]:
    parents: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parents.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    found, stack = [], [pid]
    while stack:
        for child in parents.get(stack.pop(), []):
            found.append(child)
            stack.append(child)
    return found


def _title(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode().strip()
    except OSError:
        return ""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_a_worker_killed_mid_chunk_is_retried_and_the_study_completes(cluster, tmp_path):
    # One game minute of linear Q: a chunk long enough to be caught running, even on a quiet
    # machine with warm workers; its reference is run here by the local backend.
    names = ["linear Q"]
    ref_study = _config(tmp_path, names, minutes=1.0)
    run_study(ref_study, tmp_path / "local", workers=1, progress=False)
    study = _config(tmp_path, names, minutes=1.0)
    errors: list[BaseException] = []

    def study_thread() -> None:
        try:
            run_study(study, tmp_path / "out", progress=False, ray=RayOptions())
        except BaseException as error:  # handed to the test
            errors.append(error)

    thread = threading.Thread(target=study_thread)
    thread.start()
    killed = None
    deadline = time.monotonic() + 60
    # The worker running linear Q's chunk carries the chunk's name in its process title from
    # the task's start to its end: killed while it has it, it dies mid-chunk.
    while killed is None and time.monotonic() < deadline and thread.is_alive():
        for pid in _descendants(os.getpid()):
            if _title(pid) == "ray::chunk linear-Q/0000-0001":
                os.kill(pid, signal.SIGKILL)
                killed = pid
                break
        time.sleep(0.01)
    thread.join(timeout=120)
    assert killed is not None, "no worker ran linear Q's chunk"
    assert not thread.is_alive() and not errors, errors
    _same_runs(study, tmp_path / "out", ref_study, tmp_path / "local", names)


def test_a_chunk_failing_every_retry_is_named_and_the_rest_is_kept(cluster, tmp_path,
                                                                   monkeypatch, capsys):
    # A kind whose runner always raises (math.sqrt of a ChunkRequest: TypeError), on the
    # driver's registry, which the tasks follow.
    import math

    monkeypatch.setitem(arms.ARM_KINDS, "broken", arms.ArmKind(math.sqrt))
    study = _config(tmp_path, ["random"], minutes=0.1, extra_arms=["{name: B, kind: broken}"])
    with pytest.raises(RuntimeError, match="1 chunk"):
        run_study(study, tmp_path / "out", progress=False, ray=RayOptions(retries=1))
    err = capsys.readouterr().err
    assert "chunk B/0000-0001 failed: after 2 attempts: TypeError" in err
    random = study.arms[0]
    assert all(run_path(tmp_path / "out", random, r).exists() for r in range(2))
    assert not any(run_path(tmp_path / "out", study.arms[1], r).exists() for r in range(2))


def test_missing_ray_is_named_with_the_extra(monkeypatch, tmp_path, capsys):
    from neorl_torch.cli import main

    monkeypatch.setitem(sys.modules, "ray", None)  # as if it were not installed
    with pytest.raises(ConfigError, match=r"neorl-torch\[ray\]"):
        import_ray()
    config = tmp_path / "s.yaml"
    config.write_text("name: s\nruns: 1\nminutes: 0.1\narms:\n  - {name: A, kind: random}\n")
    assert main(["study", str(config), "--out", str(tmp_path / "o"), "--backend", "ray"]) == 2
    assert "pip install 'neorl-torch[ray]'" in capsys.readouterr().err


@pytest.mark.parametrize("argv, message", [
    (["--address", "auto"], "--address and --chunk-cpus need --backend ray"),
    (["--backend", "ray", "--chunk-cpus", "dqn"], "--chunk-cpus must be KIND=N"),
    (["--backend", "ray", "--chunk-cpus", "dq=2"], "got 'dq=2'"),
    (["--backend", "ray", "--retries", "-1"],
     "--retries must be an integer >= 0, got --retries -1"),
])
def test_backend_options_are_checked(tmp_path, capsys, argv, message):
    from neorl_torch.cli import main

    config = tmp_path / "s.yaml"
    config.write_text("name: s\nruns: 1\nminutes: 0.1\narms:\n  - {name: A, kind: random}\n")
    assert main(["study", str(config), "--out", str(tmp_path / "o"), *argv]) == 2
    assert message in capsys.readouterr().err


def test_the_backend_module_loads_neither_numba_nor_torch():
    # A Ray worker imports it to run its first chunk and sizes numba's thread pool afterwards;
    # numba refuses a pool size that changes once its threads run.
    import subprocess

    code = ("import sys, neorl_torch.studies.ray_backend\n"
            "print(sorted(m for m in ('numba', 'torch', 'ray') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
