"""The field's statistics in a study's outputs (summary.csv, summary.md, improvement.csv,
windows.md, statistics.png) and in ``neorl-torch compare``, on tiny study folders written with
the project's own run-file writer."""

import csv
import json

import numpy as np
import pytest

from neorl_torch.cli import main
from neorl_torch.studies.report import plot_command, write_summary
from neorl_torch.studies.runs import (
    RUN_FILE_VERSION,
    arm_fingerprint,
    expected_bins,
    run_path,
    write_run,
)
from neorl_torch.studies.spec import study_from_dict

#: Reward per 0.2 s bin of run r, per arm; a run's R/s is 5 x its reward per bin.
#: A: 5, 10, 15, 50 R/s (IQM 12.5: the middle two; mean 20). B: 2.5, 5, 7.5, 10 R/s.
#: P(A > B) by hand: 5 beats 2.5 and ties 5 (1.5), 10 beats three and ties 10 (3.5), 15 and 50
#: beat all four (8): 13 / 16. "random" does not learn: in no probability of improvement.
PER_BIN = {"A": [1.0, 2.0, 3.0, 10.0], "B": [0.5, 1.0, 1.5, 2.0], "random": [0.0, 0.2, 0.4, 0.6]}
KINDS = {"A": "linear-q", "B": "dqn", "random": "random"}


def make_folder(path, name="s", seed=1, runs=4, arms=("A", "B", "random"), minutes=0.1,
                env=None, reference_code=None):
    """A study folder with a study.json and every run file, as ``neorl-torch study`` leaves it.

    ``reference_code`` (arm -> notes): what those arms' chunks ran as reference code, and why.
    """
    study = study_from_dict({"name": name, "runs": runs, "minutes": minutes, "seed": seed,
                             "env": env or {},
                             "arms": [{"name": a, "kind": KINDS[a]} for a in arms]})
    path.mkdir(parents=True)
    (path / "study.json").write_text(json.dumps(study.resolved(), indent=2))
    for arm in study.arms:
        nbins = expected_bins(study, arm)
        for run in range(runs):
            meta = {"version": RUN_FILE_VERSION, "fingerprint": arm_fingerprint(study, arm),
                    "arm": arm.name, "chunk": f"{arm.slug}/all", "chunk_runs": runs,
                    "agent_steps_per_second": 100.0, "chunk_wall_seconds": 1.0, "run": run,
                    "metrics": {}}
            if reference_code and arm.name in reference_code:
                meta["reference_code"] = reference_code[arm.name]
            write_run(run_path(path, arm, run), np.full(nbins, PER_BIN[arm.name][run % 4]), meta)
    return study


def _plot_args(folder, windows=None):
    return type("Args", (), {"folder": str(folder), "window": windows})()


def test_summary_gains_the_iqm_after_the_columns_it_had(tmp_path):
    study = make_folder(tmp_path / "s")
    write_summary(study, tmp_path / "s")
    with open(tmp_path / "s" / "summary.csv") as handle:
        reader = csv.DictReader(handle)
        rows = {row["arm"]: row for row in reader}
    assert reader.fieldnames[:12] == [
        "arm", "kind", "runs", "minutes", "final_proficiency", "interval95", "minutes_to_90",
        "agent_steps_per_s", "wall_seconds", "iqm", "iqm_low95", "iqm_high95"]
    a = rows["A"]
    assert float(a["final_proficiency"]) == pytest.approx(20.0)  # the Student-t mean, kept
    assert float(a["iqm"]) == pytest.approx(12.5)
    assert 5.0 <= float(a["iqm_low95"]) < 12.5 < float(a["iqm_high95"]) <= 50.0
    summary = (tmp_path / "s" / "summary.md").read_text()
    assert "| IQM | IQM 95 % interval |" in summary
    assert f"| 20.000 | ± {float(a['interval95']):.3f} | 12.500 | [{float(a['iqm_low95']):.3f}, " \
           f"{float(a['iqm_high95']):.3f}] |" in summary
    # The matrix: learning arms only; P(A > B) = 13/16 by hand, P(B > A) its complement.
    assert "## Probability of improvement (final R/s)" in summary
    assert "| P(row > column) | A | B |" in summary
    assert "| A | - | 0.81 [" in summary and "| B | 0.19 [" in summary
    with open(tmp_path / "s" / "improvement.csv") as handle:
        pairs = {(r["x"], r["y"]): r for r in csv.DictReader(handle)}
    assert set(pairs) == {("A", "B"), ("B", "A")}
    assert float(pairs["A", "B"]["probability_x_above_y"]) == pytest.approx(13 / 16)
    ab, ba = pairs["A", "B"], pairs["B", "A"]
    assert float(ab["low95"]) == pytest.approx(1 - float(ba["high95"]))
    assert (tmp_path / "s" / "statistics.png").stat().st_size > 0


def test_summary_names_each_arm_that_ran_reference_code_and_why(tmp_path):
    notes = ["dqn (the torchrl loop, not the compiled loop): the compiled loop has no prioritized",
             "OVF layer: its weights are on cuda"]
    study = make_folder(tmp_path / "s", reference_code={"B": notes})
    write_summary(study, tmp_path / "s")
    summary = (tmp_path / "s" / "summary.md").read_text()
    assert "Reference code: these arms ran" in summary
    # one line per arm, its chunks' notes once each (every run of the chunk carries them)
    assert f"- B: {notes[0]}; {notes[1]}" in summary.splitlines()
    assert not any(line.startswith(("- A:", "- random:")) for line in summary.splitlines())
    clean = make_folder(tmp_path / "c")
    write_summary(clean, tmp_path / "c")
    assert "Reference code" not in (tmp_path / "c" / "summary.md").read_text()


def test_one_learning_arm_writes_no_improvement_table(tmp_path):
    study = make_folder(tmp_path / "s", arms=("A", "random"))
    write_summary(study, tmp_path / "s")
    assert "Probability of improvement" not in (tmp_path / "s" / "summary.md").read_text()
    assert not (tmp_path / "s" / "improvement.csv").exists()


def test_plot_window_gives_the_iqm_and_improvement_over_the_window(tmp_path, capsys):
    make_folder(tmp_path / "s")
    plot_command(_plot_args(tmp_path / "s", ["0-0.05"]))
    table = (tmp_path / "s" / "windows.md").read_text()
    # Constant rewards: the window's R/s of each run is its whole run's.
    assert "| arm | runs | IQM 0-0.05 | 95 % interval |" in table
    assert "| A | 4 | 12.500 | [" in table
    assert "## Probability of improvement (R/s over minutes 0-0.05)" in table
    assert "| A | - | 0.81 [" in table


# ---------------------------------------------------------------------- neorl-torch compare
def test_compare_two_folders_on_the_same_worlds(tmp_path, capsys):
    make_folder(tmp_path / "one", name="one")
    make_folder(tmp_path / "two", name="two", arms=("A", "B"))
    out = tmp_path / "cmp"
    assert main(["compare", str(tmp_path / "one"), str(tmp_path / "two"), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    # The names clash across the folders: <study>/<arm>; "random" is unique.
    assert "| one/A | linear-q | 4 | 0.1 | 20.000 |" in text
    assert "| two/B | dqn | 4 | 0.1 | 6.250 |" in text
    assert "| random | random |" in text
    assert "| P(row > column) | one/A | one/B | two/A | two/B |" in text
    assert "| one/A | - | 0.81 [" in text and "| 0.50 [" in text  # A vs A: ties, 1/2
    assert "†" not in text and "W2" not in text
    assert (out / "compare.md").read_text() in text
    with open(out / "compare.csv") as handle:
        rows = {r["arm"]: r for r in csv.DictReader(handle)}
    assert float(rows["one/A"]["iqm"]) == pytest.approx(12.5)
    assert rows["two/B"]["folder"] == str(tmp_path / "two")
    assert (out / "compare.png").stat().st_size > 0
    assert (out / "compare_improvement.csv").exists()


def test_compare_of_one_folder_gives_the_summary_intervals(tmp_path, capsys):
    study = make_folder(tmp_path / "s")
    write_summary(study, tmp_path / "s")
    with open(tmp_path / "s" / "summary.csv") as handle:
        a = next(r for r in csv.DictReader(handle) if r["arm"] == "A")
    assert main(["compare", str(tmp_path / "s")]) == 0
    assert f"12.500 | [{float(a['iqm_low95']):.3f}, {float(a['iqm_high95']):.3f}] |" \
        in capsys.readouterr().out


def test_compare_refuses_different_seeds_and_labels_them_when_allowed(tmp_path, capsys):
    make_folder(tmp_path / "one", name="one", seed=1)
    make_folder(tmp_path / "two", name="two", seed=2)
    folders = [str(tmp_path / "one"), str(tmp_path / "two")]
    assert main(["compare", *folders]) == 2
    captured = capsys.readouterr()
    assert "did not run on the same worlds" in captured.err
    assert "W2: differs from W1 in seed 1 vs 2 (two/A, two/B, two/random)" in captured.err
    assert "one/A, one/B, one/random" in captured.err and "Traceback" not in captured.err
    assert captured.out == ""
    assert main(["compare", *folders, "--allow-different-worlds"]) == 0
    text = capsys.readouterr().out
    assert "| one/A | linear-q | W1 |" in text and "| two/A | linear-q | W2 |" in text
    assert "| one/A | - | 0.81 [0." in text  # same worlds: no dagger
    assert "| two/A | 0.50 [" in text and "] † |" in text
    assert "† the two arms did not run on the same worlds" in text


@pytest.mark.parametrize(("second", "difference"), [
    ({"runs": 3}, "runs 0-3 vs 0-2"),
    ({"env": {"num_creeps": 4}}, "env.num_creeps 3 vs 4"),
])
def test_compare_refuses_other_run_ids_or_another_world_config(tmp_path, capsys, second,
                                                               difference):
    make_folder(tmp_path / "one", name="one")
    make_folder(tmp_path / "two", name="two", **second)
    assert main(["compare", str(tmp_path / "one"), str(tmp_path / "two")]) == 2
    assert difference in capsys.readouterr().err


def test_compare_window_scores_those_minutes(tmp_path, capsys):
    make_folder(tmp_path / "one", name="one", minutes=0.2)
    assert main(["compare", str(tmp_path / "one"), "--window", "0.1-0.2"]) == 0
    text = capsys.readouterr().out
    assert "Score of a run: R/s over game minutes 0.1-0.2." in text
    assert "| A | linear-q | 4 | 0.2 | 20.000 |" in text


@pytest.mark.parametrize(("setup", "argv", "message"), [
    (None, ["{tmp}/missing"], "does not exist"),
    ("empty", ["{tmp}/empty"], "no finished run"),
    ("one", ["{tmp}/one", "--window", "5-2"], "--window must be START-END"),
    ("one", ["{tmp}/one", "--window", "0-1"], "ends after the runs of A (0.1 min)"),
    ("one", ["{tmp}/one", "{tmp}/one"], "given twice"),
    ("plain", ["{tmp}/plain"], "holds no study.json"),
])
def test_compare_bad_input_exits_2_with_a_message(tmp_path, capsys, setup, argv, message):
    if setup == "one":
        make_folder(tmp_path / "one", name="one")
    elif setup == "empty":
        make_folder(tmp_path / "empty", name="empty", runs=2)
        for path in (tmp_path / "empty" / "runs").rglob("*.npz"):
            path.unlink()
    elif setup == "plain":
        (tmp_path / "plain").mkdir()
    assert main(["compare", *[a.format(tmp=tmp_path) for a in argv]]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
