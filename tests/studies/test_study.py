"""The study runner: per-run files, resume without redoing or losing runs, config checks."""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from neorl_torch.config import ConfigError
from neorl_torch.studies import arms
from neorl_torch.studies.report import plot_command
from neorl_torch.studies.runner import (
    CHUNK_START_SECONDS,
    estimated_wall_seconds,
    longest_first_makespan,
    plan_chunk_runs,
    plan_jobs,
    run_study,
)
from neorl_torch.studies.runs import run_path
from neorl_torch.studies.spec import load_study
from neorl_torch.train.chunks import ArmResult

CALLS: list[tuple[str, list[int]]] = []
INTERRUPT_AFTER: list[int] = []


def fake_run(request):
    """A deterministic stand-in arm: reward of run r in bin j is (r + 1) * (j % 3)."""
    CALLS.append((request.arm, list(request.run_ids)))
    if INTERRUPT_AFTER and len(CALLS) > INTERRUPT_AFTER[0]:
        raise KeyboardInterrupt
    nbins = round(request.minutes * 60 / 0.2)
    rewards = np.array([[(r + 1) * (j % 3) for j in range(nbins)] for r in request.run_ids], float)
    if request.progress is not None:
        request.progress(request.minutes)
    return ArmResult(rewards=rewards, agent_steps_per_second=1000.0, wall_seconds=0.5)


@pytest.fixture(autouse=True)
def fake_kind(monkeypatch):
    monkeypatch.setitem(arms.ARM_KINDS, "fake", arms.ArmKind(fake_run))
    CALLS.clear()
    INTERRUPT_AFTER.clear()


def _study_file(tmp_path, runs=4, extra=""):
    path = tmp_path / "s.yaml"
    path.write_text(
        f"name: s\nruns: {runs}\nminutes: 0.1\nseed: 1\nchunk_runs: 2\n{extra}"
        "arms:\n  - {name: A, kind: fake}\n  - {name: B/2, kind: fake}\n"
    )
    return path


def test_study_writes_runs_tables_and_figure(tmp_path):
    study = load_study(_study_file(tmp_path))
    out = tmp_path / "out"
    rows = run_study(study, out, workers=1, progress=False)
    assert sorted(CALLS) == [("A", [0, 1]), ("A", [2, 3]), ("B/2", [0, 1]), ("B/2", [2, 3])]
    assert (out / "runs" / "B-2" / "run_0003.npz").exists()
    for name in ("summary.csv", "summary.md", "proficiency.png", "study.json"):
        assert (out / name).stat().st_size > 0
    # Run r gets (r+1) * (j % 3) per bin: the last 10 % of 30 bins (bins 27..29) average to 1
    # per bin, i.e. (r+1) * 5 R/s; the mean over runs 0..3 is 2.5 * 5 = 12.5 R/s.
    assert rows[0]["runs"] == 4
    assert rows[0]["final_proficiency"] == pytest.approx(12.5)


def test_rerun_skips_finished_runs(tmp_path):
    study = load_study(_study_file(tmp_path))
    out = tmp_path / "out"
    run_study(study, out, workers=1, progress=False)
    stamp = run_path(out, study.arms[0], 1).stat().st_mtime_ns
    CALLS.clear()
    run_study(study, out, workers=1, progress=False)
    assert CALLS == []
    assert run_path(out, study.arms[0], 1).stat().st_mtime_ns == stamp


def test_a_water_maze_study_resumes_though_its_config_holds_a_tuple(tmp_path):
    # The maze's platform_position is a tuple in the config and a list in study.json: the same.
    path = tmp_path / "m.yaml"
    path.write_text("name: m\ntask: watermaze\nruns: 2\nminutes: 0.1\nseed: 1\n"
                    "env: {platform_position: [150, 90]}\narms:\n  - {name: A, kind: fake}\n")
    out = tmp_path / "out"
    run_study(load_study(path), out, workers=1, progress=False)
    assert json.loads((out / "study.json").read_text())["env"]["platform_position"] == [150, 90]
    CALLS.clear()
    run_study(load_study(path), out, workers=1, progress=False)  # was: "holds another config"
    assert CALLS == []
    path.write_text(path.read_text().replace("[150, 90]", "[150, 91]"))
    with pytest.raises(ConfigError, match=re.escape(
            "env.platform_position: [150.0, 90.0] -> [150.0, 91.0]")):
        run_study(load_study(path), out, workers=1, progress=False)


def test_interrupted_study_resumes_without_redoing_or_losing_runs(tmp_path):
    study = load_study(_study_file(tmp_path))
    out = tmp_path / "out"
    INTERRUPT_AFTER.append(2)  # the third chunk is interrupted (Ctrl-C)
    with pytest.raises(KeyboardInterrupt):
        run_study(study, out, workers=1, progress=False)
    finished = {p.relative_to(out) for p in out.glob("runs/*/run_*.npz")}
    assert len(finished) == 4  # two chunks of two runs, written as they ended
    stamps = {p: (out / p).stat().st_mtime_ns for p in finished}
    INTERRUPT_AFTER.clear()
    CALLS.clear()
    run_study(study, out, workers=1, progress=False)
    assert len(CALLS) == 2  # only the two chunks that were not done
    assert all((out / p).stat().st_mtime_ns == t for p, t in stamps.items())
    assert len(list(out.glob("runs/*/run_*.npz"))) == 8


@pytest.mark.parametrize("damage", ["truncate", "garbage", "wrong_bins"])
def test_corrupt_or_partial_run_file_is_detected_and_redone(tmp_path, damage):
    study = load_study(_study_file(tmp_path))
    out = tmp_path / "out"
    run_study(study, out, workers=1, progress=False)
    path = run_path(out, study.arms[1], 2)
    if damage == "truncate":
        path.write_bytes(path.read_bytes()[:100])
    elif damage == "garbage":
        path.write_bytes(b"not an npz file")
    else:
        with np.load(path) as data:
            np.savez(path, rewards=data["rewards"][:-1], meta=data["meta"])
    CALLS.clear()
    run_study(study, out, workers=1, progress=False)
    assert CALLS == [("B/2", [2])]
    with np.load(path) as data:
        assert data["rewards"].shape == (30,)


def test_changed_config_for_the_same_folder_is_refused_naming_the_change(tmp_path):
    out = tmp_path / "out"
    run_study(load_study(_study_file(tmp_path)), out, workers=1, progress=False)
    changed = load_study(_study_file(tmp_path, extra="env: {num_creeps: 4}\n"))
    with pytest.raises(ConfigError, match=re.escape("env.num_creeps: 3 -> 4")):
        run_study(changed, out, workers=1, progress=False)


def test_plot_redraws_from_saved_runs_alone(tmp_path):
    out = tmp_path / "out"
    run_study(load_study(_study_file(tmp_path)), out, workers=1, progress=False)
    for name in ("summary.csv", "summary.md", "proficiency.png"):
        (out / name).unlink()
    CALLS.clear()
    plot_command(type("Args", (), {"folder": str(out)})())
    assert CALLS == []
    assert (out / "proficiency.png").exists()
    assert "| A | 4 |" in (out / "summary.md").read_text()


def _paper_study(tmp_path, arms_yaml, runs=100, minutes=160):
    path = tmp_path / "s.yaml"
    path.write_text(f"name: s\nruns: {runs}\nminutes: {minutes}\narms:\n{arms_yaml}")
    return load_study(path)


def _uniform_plan_makespans(study, workers):
    """Estimated wall time of every plan that gives all arms one chunk size (or their kind's
    largest, where that is smaller)."""
    spans = []
    for size in range(1, max(study.arm_runs(a) for a in study.arms) + 1):
        seconds = []
        for arm in study.arms:
            cost, runs = arms.chunk_cost(arm.kind, arm.params), study.arm_runs(arm)
            own = min(size, cost.max_runs)
            full, rest = divmod(runs, own)
            seconds += [CHUNK_START_SECONDS + cost.seconds(n, study.arm_minutes(arm))
                        for n in [own] * full + ([rest] if rest else [])]
        spans.append(longest_first_makespan(seconds, workers))
    return spans


def _plan_makespan(study, workers):
    plan = plan_chunk_runs(study, workers)
    seconds = []
    for arm in study.arms:
        cost, runs = arms.chunk_cost(arm.kind, arm.params), study.arm_runs(arm)
        full, rest = divmod(runs, plan[arm.name])
        seconds += [CHUNK_START_SECONDS + cost.seconds(n, study.arm_minutes(arm))
                    for n in [plan[arm.name]] * full + ([rest] if rest else [])]
    return longest_first_makespan(seconds, workers)


def test_chunk_plan_splits_a_single_arm_over_the_workers(tmp_path):
    study = _paper_study(tmp_path, "  - {name: neo, kind: neorl}\n")
    assert plan_chunk_runs(study, 1) == {"neo": 50}  # the kind's largest chunk
    assert plan_chunk_runs(study, 2) == {"neo": 50}
    assert plan_chunk_runs(study, 4) == {"neo": 25}
    assert plan_chunk_runs(_paper_study(tmp_path, "  - {name: neo, kind: neorl}\n", runs=1),
                           2) == {"neo": 1}


def test_chunk_plan_gives_kinds_with_a_large_fixed_cost_large_chunks(tmp_path):
    study = _paper_study(tmp_path, "  - {name: lq, kind: linear-q}\n"
                                   "  - {name: dqn, kind: dqn, params: {observation: nres}}\n")
    # One worker: nothing to gain from splitting, so the fewest chunks each kind allows.
    assert plan_chunk_runs(study, 1) == {"lq": 100, "dqn": arms.CHUNK_COSTS["dqn-nres"].max_runs}
    # Two workers: the DQN chunks fill both; linear Q's one chunk would end last, so it is split
    # in two, which costs more CPU (its fixed cost twice) but ends sooner.
    assert plan_chunk_runs(study, 2)["lq"] == 50


@pytest.mark.parametrize("workers", [1, 2, 3, 8, 64])
@pytest.mark.parametrize("config", ["neorl-vs-dqn", "compositionality", "generality",
                                    "latent-watermaze", "quickstart", "decline-ablation"])
def test_chunk_plan_is_within_limits_and_no_slower_than_any_uniform_size(config, workers):
    study = load_study(Path(__file__).parents[2] / "configs" / f"{config}.yaml",
                       {"runs": 100, "minutes": 160})
    plan = plan_chunk_runs(study, workers)
    for arm in study.arms:
        assert 1 <= plan[arm.name] <= arms.chunk_cost(arm.kind, arm.params).max_runs
    assert _plan_makespan(study, workers) <= min(_uniform_plan_makespans(study, workers)) + 1e-6


def test_costliest_chunks_are_planned_first(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(
        "name: s\nruns: 4\nminutes: 1\narms:\n  - {name: rand, kind: random}\n"
        "  - {name: neo, kind: neorl}\n  - {name: long neo, kind: neorl, minutes: 10}\n"
        "  - {name: dqn, kind: dqn, params: {observation: nres}}\n"
    )
    jobs, done = plan_jobs(load_study(path), tmp_path / "out", workers=2)
    assert done == 0
    costs = [arms.chunk_cost(job.arm.kind, job.arm.params).seconds(
        len(job.run_ids), job.request.minutes) for job in jobs]
    assert costs == sorted(costs, reverse=True)
    names = [job.arm.name for job in jobs]
    assert names.index("long neo") < names.index("neo")  # same kind, ten times the minutes
    assert sorted(r for job in jobs if job.arm.name == "dqn" for r in job.run_ids) == [0, 1, 2, 3]


def test_plot_windows_table_from_saved_runs(tmp_path, capsys):
    out = tmp_path / "out"
    run_study(load_study(_study_file(tmp_path, runs=3)), out, workers=1, progress=False)
    plot_command(type("Args", (), {"folder": str(out), "window": ["0-0.05", "0.05-0.1"]})())
    table = (out / "windows.md").read_text()
    assert table in capsys.readouterr().out
    # Run r earns (r+1) * (j % 3) per 0.2 s bin. Minutes 0-0.05 are bins 0..14: mean 1 per bin,
    # i.e. (r+1) * 5 R/s, so the mean over runs 0..2 is 10 R/s; the interval is Student-t over
    # the runs' 5, 10, 15 R/s.
    half = stats.t.ppf(0.975, 2) * 5 / np.sqrt(3)
    assert f"| A | 3 | 0.1 | 10.000 ± {half:.3f} | 10.000 ± {half:.3f} |" in table


def test_plot_refuses_a_window_past_every_arm_before_writing(tmp_path):
    out = tmp_path / "out"
    run_study(load_study(_study_file(tmp_path)), out, workers=1, progress=False)
    (out / "summary.md").unlink()
    for window in ("0-1", "5-2", "ten-15"):
        with pytest.raises(ConfigError, match="--window"):
            plot_command(type("Args", (), {"folder": str(out), "window": [window]})())
    assert not (out / "summary.md").exists() and not (out / "windows.md").exists()


@pytest.mark.parametrize(
    ("yaml_text", "message"),
    [
        ("name: s\narms: [{name: A, kind: fake}]\nrnus: 3\n", "unknown key rnus"),
        ("name: s\narms: [{name: A, kind: fake, parms: {}}]\n", "unknown key arms[0].parms"),
        ("name: s\narms: [{name: A, kind: sac}]\n", "arm 'A': kind must be one of"),
        ("name: s\narms: [{name: A, kind: fake}, {name: A, kind: fake}]\n",
         "arm names must be distinct"),
        ("name: s\narms: [{name: A, kind: neorl, params: {agent: {gama: 0.9}}}]\n",
         "unknown key arm 'A' params.agent.gama"),
        ("name: s\nminutes: -1\narms: [{name: A, kind: fake}]\n",
         "minutes must be a number in (0, 1e+06]"),
        # An arm that cannot run on the study's task is refused before any run starts.
        ("name: s\ntask: watermaze\narms: [{name: A, kind: linear-q}]\n",
         "arm 'A' params: kind 'linear-q' (its NRES features read the creeps) runs on task"),
        ("name: s\ntask: watermaze\narms: [{name: A, kind: dqn}]\n",
         "arm 'A' params.observation='vector' reads WaterWorld's creeps and needs task"),
        ("name: s\narms: [{name: A, kind: dqn, params: {observation: pixels}}]\n",
         "arm 'A' params.observation='pixels' reads the water maze's image"),
        ("name: s\narms: [{name: A, kind: neorl, params: {modality: latent}}]\n",
         "arm 'A' params.modality is read on task 'watermaze' only"),
        ("name: s\ntask: watermaze\narms: [{name: A, kind: neorl, params: {agent: "
         "{modalities: [ovc]}}}]\n", "arm 'A' params.agent.modalities is not read on task"),
        ("name: s\ntask: watermaze\narms: [{name: A, kind: neorl, params: {agent: "
         "{anticipation: max}}}]\n",
         "arm 'A' params.agent.anticipation must be one of ['raw', 'resolution-max']"),
        ("name: s\ntask: watermaze\narms: [{name: A, kind: neorl, params: {anticipation: "
         "raw}}]\n", "arm 'A' params.anticipation is read from arm 'A' params.agent.anticipation"),
    ],
)
def test_study_config_errors_name_the_bad_key(tmp_path, yaml_text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml_text)
    with pytest.raises(ConfigError, match=re.escape(message)):
        load_study(path)


@pytest.mark.parametrize(
    "name", ["quickstart", "generality", "compositionality", "neorl-vs-dqn", "latent-learning",
             "latent-watermaze", "resolution-subsets", "paper-scale-pc-ovc", "decline-ablation",
             "decline-ablation-maze", "paper-scale-recommended"]
)
def test_shipped_study_configs_load(name):
    study = load_study(f"configs/{name}.yaml")
    assert study.arms and json.dumps(study.resolved())


def _children(pid: int) -> list[int]:
    """Live child processes of ``pid`` (Linux /proc)."""
    children = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            children.append(int(stat.parent.name))
    return children


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_killed_study_takes_its_workers_with_it(tmp_path):
    # Two real worker processes on a long random-policy study; `kill` (SIGTERM) reaches only the
    # study process, and the workers must not go on computing chunks nobody will store.
    config = tmp_path / "s.yaml"
    config.write_text("name: s\nruns: 2\nminutes: 30\narms:\n  - {name: A, kind: random}\n"
                      "  - {name: B, kind: random}\n")
    code = ("from pathlib import Path\n"
            "from neorl_torch.studies.runner import load_study, run_study\n"
            f"run_study(load_study({str(config)!r}), Path({str(tmp_path / 'out')!r}), "
            "workers=2, progress=False)\n")
    study = subprocess.Popen([sys.executable, "-c", code], cwd=tmp_path)
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(workers) < 2:
            time.sleep(0.5)
            assert study.poll() is None, "the study process ended before it was killed"
            # the pool's workers are the children that are not the resource tracker
            workers = [p for p in _children(study.pid)
                       if "resource_tracker" not in Path(f"/proc/{p}/cmdline").read_text()]
        assert len(workers) >= 2, "the study did not start its workers"
        time.sleep(2.0)  # let them import and start their chunks
        study.send_signal(signal.SIGTERM)
        study.wait(timeout=30)
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and any(_alive(p) for p in workers):
            time.sleep(0.2)
        assert not any(_alive(p) for p in workers)
    finally:
        if study.poll() is None:
            study.kill()
        for pid in workers:  # never leave a stray worker behind, even when the test fails
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_the_worker_module_loads_neither_numba_nor_torch():
    # A spawned worker imports it before init_worker sizes the thread pools; numba imported
    # earlier starts its pool at every core and then refuses the smaller size when a kernel is
    # compiled (neoRL chunks failed at their first value map, after one game minute).
    code = ("import sys, neorl_torch.studies.worker\n"
            "print(sorted(m for m in ('numba', 'torch') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_maze_study_plots_again_and_draws_escape_latency_by_trial(tmp_path):
    # A real (tiny) water-maze study: its study.json holds the platform position as a list, which
    # plot must read back as the config it was (a tuple in WaterMazeConfig).
    config = tmp_path / "maze.yaml"
    config.write_text("name: m\ntask: watermaze\nruns: 2\nminutes: 0.1\n"
                      "arms:\n  - {name: R, kind: random}\n  - {name: C, kind: chase}\n")
    out = tmp_path / "out"
    run_study(load_study(config), out, workers=1, progress=False)
    assert (out / "escape_latency.png").exists()
    trials = json.loads(str(np.load(run_path(out, load_study(config).arms[1], 0))["meta"]))
    assert len(trials["trials"]) >= 5  # chase: a trial well under a second
    (out / "escape_latency.png").unlink()
    plot_command(type("Args", (), {"folder": str(out)})())
    assert (out / "escape_latency.png").exists()


def test_chunk_cost_follows_the_arm_params():
    assert arms.chunk_cost("dqn", {"observation": "nres"}) is arms.CHUNK_COSTS["dqn-nres"]
    assert arms.chunk_cost("dqn", {}) is arms.CHUNK_COSTS["dqn-vector"]  # the default input
    assert arms.chunk_cost("neorl", {"modality": "latent"}) is arms.CHUNK_COSTS["neorl-latent"]
    # the recommended agent's velocity blocks hold 38.5 MB per run: smaller chunks
    big = arms.chunk_cost("neorl", {"agent": {"velocity_tiles": 5}})
    assert big is arms.CHUNK_COSTS["neorl-velocity-tiles"]
    assert big.max_runs < arms.CHUNK_COSTS["neorl"].max_runs
    assert arms.chunk_cost("no-such-kind", {}) is arms.DEFAULT_CHUNK_COST


def test_the_wall_time_estimate_schedules_chunk_costs_on_the_workers(tmp_path):
    study = _paper_study(tmp_path, "  - {name: dqn, kind: dqn, params: {observation: nres}}\n",
                         runs=50, minutes=10)
    jobs, _ = plan_jobs(study, tmp_path / "out", workers=2)
    chunk = CHUNK_START_SECONDS + arms.CHUNK_COSTS["dqn-nres"].seconds(25, 10)
    assert [len(job.run_ids) for job in jobs] == [25, 25]
    assert estimated_wall_seconds(jobs, 2) == pytest.approx(chunk)  # side by side
    assert estimated_wall_seconds(jobs, 1) == pytest.approx(2 * chunk)  # one after the other
    assert estimated_wall_seconds([], 2) == 0.0


def test_a_study_prints_its_wall_time_estimate(tmp_path, capsys):
    run_study(load_study(_study_file(tmp_path)), tmp_path / "out", workers=1, progress=False)
    printed = capsys.readouterr().out
    assert re.search(r"4 chunks to run on 1 workers \(their work about \d+ s on 1 quiet core "
                     r"\(the arms' chunk costs, measured on a quiet machine\); this machine's "
                     r"load is [\d.]+ on \d+ cores", printed)
    assert "the progress bar's ETA follows the measured rate once chunks report" in printed
