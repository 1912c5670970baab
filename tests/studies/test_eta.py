"""The study's time left: the quiet-core estimate, what it assumes, and the measured ETA.

Fake chunk estimates and progress reports at fake clock readings; every figure below is worked
out by hand from StudyEta's rule (work done = sum of E_j * f_j, rate = done / elapsed, time left
= max(work left / rate, largest piece left * workers / rate)).
"""

from __future__ import annotations

import pytest

from neorl_torch.studies import runner
from neorl_torch.studies.eta import MEASURED_AFTER, StudyEta, estimate_line

#: Two chunks: a (100 estimated s, 10 game min per run) and b (300 s, 10 min); 2 workers; the
#: plan's quiet-core wall estimate is 300 s (b alone on one worker, a beside it).
CHUNKS = {"a": (100.0, 10.0), "b": (300.0, 10.0)}


def eta(workers=2, estimated_wall=300.0):
    return StudyEta(CHUNKS, workers, estimated_wall, start=1000.0)


def test_before_any_report_the_eta_is_the_quiet_estimate_less_the_time_spent():
    assert eta().remaining({}, now=1040.0) == (260.0, False)
    assert eta().remaining({"a": 0.0}, now=1400.0) == (0.0, False)  # never below zero
    assert eta().text({}, now=1040.0) == "ETA ~4 min (quiet-core estimate)"


def test_reports_below_the_threshold_keep_the_estimate():
    # a's 10 minutes are 100 s of the 400; a report of 0.03 min is 0.3 s, under 1 % (4 s).
    assert MEASURED_AFTER == 0.01
    assert eta().remaining({"a": 0.03}, now=1010.0) == (290.0, False)


def test_the_measured_rate_takes_over_once_chunks_report():
    # 50 s of a's work done in 50 s: rate 1; left 50 (a) + 300 (b); b's 300 s on one worker at
    # half the rate of two: max(350 / 1, 300 * 2 / 1) = 600 s.
    assert eta().remaining({"a": 5.0}, now=1050.0) == (600.0, True)
    # a done, b half done at 100 s: 100 + 150 = 250 done, rate 2.5; left 150:
    # max(150 / 2.5, 150 * 2 / 2.5) = 120 s.
    seconds, measured = eta().remaining({"a": 10.0, "b": 5.0}, now=1100.0)
    assert measured and seconds == pytest.approx(120.0)
    assert eta().text({"a": 10.0, "b": 5.0}, now=1100.0) == "ETA 2 min (measured)"


def test_a_loaded_machine_shows_in_the_measured_eta():
    # One worker, one chunk of 200 estimated s running at half speed: 25 % done after 100 s.
    # The quiet estimate says 100 s left; the measured rate (0.5) says 150 / 0.5 = 300 s.
    single = StudyEta({"c": (200.0, 4.0)}, 1, 200.0, start=0.0)
    assert single.remaining({"c": 1.0}, now=100.0) == (300.0, True)
    assert single.remaining({}, now=100.0) == (100.0, False)


def test_reports_beyond_a_chunks_minutes_count_as_done_and_no_more():
    assert eta().remaining({"a": 25.0, "b": 10.0}, now=1100.0) == (0.0, True)


def test_the_estimate_line_says_what_it_assumes_and_the_load():
    line = estimate_line(720.0, 2, load=13.5, cores=2)
    assert line.startswith("their work about 12 min on 2 quiet cores")
    assert "this machine's load is 13.5 on 2 cores, so expect about 6.8 times longer" in line
    assert "ETA follows the measured rate once chunks report" in line
    quiet = estimate_line(40.0, 1, load=0.4, cores=2)
    assert quiet.startswith("their work about 40 s on 1 quiet core (")
    assert "load is 0.4 on 2 cores;" in quiet and "expect" not in quiet
    assert "load" not in estimate_line(40.0, 1, load=None, cores=None)


def test_the_runner_weighs_chunks_by_their_estimated_cost(tmp_path):
    from neorl_torch.studies.spec import study_from_dict

    study = study_from_dict({"name": "eta", "runs": 4, "minutes": 2.0, "seed": 1, "env": {},
                             "chunk_runs": 2,
                             "arms": [{"name": "random", "kind": "random"},
                                      {"name": "chase", "kind": "chase"}]})
    jobs, done = runner.plan_jobs(study, tmp_path, workers=2)
    estimates = runner.chunk_estimates(jobs)
    assert done == 0 and len(estimates) == 4
    for job in jobs:
        cost = runner.chunk_cost(job.arm.kind, job.arm.params)
        seconds, minutes = estimates[job.key]
        assert minutes == 2.0
        assert seconds == runner.CHUNK_START_SECONDS + 2.0 * (cost.fixed + 2 * cost.per_run)
    assert runner.estimated_wall_seconds(jobs, 2) == runner.longest_first_makespan(
        [s for s, _ in estimates.values()], 2)
