"""Desire schedules: their check, the desire over time, the switch markers, the measure."""

import math

import numpy as np
import pytest

from neorl_torch.config import ConfigError
from neorl_torch.studies.desire_switch import favourite, run_measures, switches
from neorl_torch.studies.neorl_arm import _scheduled_desire
from neorl_torch.train.neorl_params import check_desire_schedule, desire_at, validate_neorl

FLIPS = [{"minute": 10, "desire": [-1.0, 1.0]}, {"minute": 11, "desire": [1.0, -1.0]}]


def test_schedule_gives_the_desire_of_its_last_entry_reached():
    assert desire_at(FLIPS, [1.0, -1.0], 9.99) == [1.0, -1.0]
    assert desire_at(FLIPS, [1.0, -1.0], 10.0) == [-1.0, 1.0]
    assert desire_at(FLIPS, [1.0, -1.0], 10.5) == [-1.0, 1.0]
    assert desire_at(FLIPS, [1.0, -1.0], 30.0) == [1.0, -1.0]


@pytest.mark.parametrize(("schedule", "message"), [
    ([], "must be a non-empty list"),
    ([{"minute": 5, "desire": [1, 1]}, {"minute": 5, "desire": [0, 1]}],
     r"desire_schedule\[1\].minute must be after the previous entry's \(5\)"),
    ([{"minute": 5, "desire": [1]}], r"desire_schedule\[0\].desire must be \[green, red\]"),
    ([{"minute": -1, "desire": [1, 0]}], r"desire_schedule\[0\].minute"),
    ([{"at": 1, "desire": [1, 0]}], r"desire_schedule\[0\] must be \{minute: m"),
    ([{"minute": 1, "desire": [1, float("nan")]}], "two finite numbers"),
])
def test_bad_schedules_are_refused_naming_the_entry(schedule, message):
    with pytest.raises(ConfigError, match=message):
        check_desire_schedule(schedule, "arms[0].params.desire_schedule")


def test_schedule_and_latent_phase_are_not_both_given():
    with pytest.raises(ConfigError, match="give one"):
        validate_neorl({"desire_schedule": FLIPS, "desire_after_minutes": 3}, "arms[0].params")
    arm = validate_neorl({"desire_schedule": FLIPS}, "arms[0].params")
    assert arm.desire_schedule[0] == {"minute": 10.0, "desire": [-1.0, 1.0]}


class _Logger:
    def __init__(self):
        self.records = []

    def scalars(self, metrics, step):
        self.records.append((step, metrics))


class _Agent:
    def __init__(self):
        self.desires = []

    def set_desire(self, desire):
        self.desires.append(list(desire))


class _Trainer:
    def __init__(self):
        self.agent = _Agent()
        self.recorder = type("Recorder", (), {"logger": _Logger()})()


def test_switches_set_the_desire_once_and_leave_a_marker_at_their_step():
    trainer = _Trainer()
    on_phase = _scheduled_desire(FLIPS, [1.0, -1.0], steps_per_minute=100)
    for step in range(0, 1300, 10):  # batches of 10 steps
        on_phase(trainer, step)
    assert trainer.agent.desires == [[1.0, -1.0], [-1.0, 1.0], [1.0, -1.0]]
    assert trainer.recorder.logger.records == [
        (0, {"desire/green": 1.0, "desire/red": -1.0}),
        (1000, {"desire/green": -1.0, "desire/red": 1.0}),
        (1100, {"desire/green": 1.0, "desire/red": -1.0}),
    ]


def test_switch_events_follow_the_favourite_kind():
    assert favourite([1, -1]) == 0 and favourite([-1, 1]) == 1 and favourite([0, 0]) is None
    schedule = [{"minute": 1, "desire": [0.0, 0.0]}, *FLIPS]
    # (0, 0) wants nothing: no event; then red (from green), then green (from red).
    assert switches(schedule, [1.0, -1.0]) == [(10, 1, 0), (11, 0, 1)]


def test_rates_and_latency_after_a_switch_by_hand():
    bins = 200  # 40 s of 0.2 s bins; a switch at 20 s (minute 1/3)
    green, red = np.zeros(bins, int), np.zeros(bins, int)
    green[[10, 40, 60]] = 1  # of these only bin 60 lies in the 10 s before the switch (50..99)
    red[[103, 120]] = 1  # after: first red in bin 103 -> 4 bins = 0.8 s after the switch
    green[130] = 2
    m = run_measures(green, red, [(1 / 3, 1, 0)], window=10.0)
    assert m["new_rate"] == pytest.approx(0.2)  # 2 reds in 10 s
    assert m["old_rate"] == pytest.approx(0.2)  # 2 greens in 10 s
    assert m["before_rate"] == pytest.approx(0.1)  # bin 60 only, of bins 50..99
    assert m["latency"] == pytest.approx(0.8) and m["caught"] == 1.0
    none = run_measures(green, np.zeros(bins, int), [(1 / 3, 1, 0)], window=10.0)
    assert math.isnan(none["latency"]) and none["caught"] == 0.0
    with pytest.raises(ValueError, match="no switch of the schedule can be measured"):
        run_measures(green, red, [(0.7, 1, 0)], window=10.0)
