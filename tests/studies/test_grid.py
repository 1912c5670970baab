"""Parameter grids in study configs: expansion, names, checks, and the plot's tables."""

import json
from types import SimpleNamespace

import numpy as np
import pytest

from neorl_torch.config import ConfigError
from neorl_torch.studies import arms
from neorl_torch.studies.report import plot_command
from neorl_torch.studies.runner import run_study
from neorl_torch.studies.spec import load_study
from neorl_torch.train.chunks import ArmResult


def _load(tmp_path, arms_text, extra=""):
    path = tmp_path / "g.yaml"
    path.write_text(f"name: g\nruns: 2\nminutes: 0.1\n{extra}arms:\n{arms_text}")
    return load_study(path)


def test_a_grid_expands_into_one_arm_per_combination_in_config_order(tmp_path):
    study = _load(tmp_path, """\
  - name: PC+OVC
    kind: neorl
    params: {agent: {modalities: [pc, ovc], epsilon: 0.01}}
    grid:
      agent.alpha: [0.05, 0.1]
      agent.gamma: [0.98, 0.99]
  - name: chase
    kind: chase
""")
    assert [a.name for a in study.arms] == [
        "PC+OVC alpha=0.05 gamma=0.98", "PC+OVC alpha=0.05 gamma=0.99",
        "PC+OVC alpha=0.1 gamma=0.98", "PC+OVC alpha=0.1 gamma=0.99", "chase",
    ]
    first = study.arms[2]
    assert first.params == {"agent": {"modalities": ["pc", "ovc"], "epsilon": 0.01,
                                      "alpha": 0.1, "gamma": 0.98}}
    assert first.grid_of == "PC+OVC"
    assert first.grid_point == {"agent.alpha": 0.1, "agent.gamma": 0.98}
    assert first.kind == "neorl" and study.arm_runs(first) == 2
    # Each combination is an arm of its own: its own seed and folder.
    assert len({study.arm_seed(a) for a in study.arms}) == 5
    assert study.arms[0].slug == "PC-OVC-alpha-0.05-gamma-0.98"
    # study.json keeps the combinations; a plain arm reads as before grids existed.
    resolved = study.resolved()["arms"]
    assert resolved[0]["grid_point"] == {"agent.alpha": 0.05, "agent.gamma": 0.98}
    assert "grid_of" not in resolved[4] and "grid_point" not in resolved[4]


def test_grid_names_join_list_values_and_keep_clashing_keys_whole(tmp_path):
    study = _load(tmp_path, """\
  - name: N
    kind: neorl
    grid:
      agent.modalities: [[pc, ovc], [pc]]
      batch_seconds: [0.2]
""")
    assert [a.name for a in study.arms] == ["N modalities=pc+ovc batch_seconds=0.2",
                                            "N modalities=pc batch_seconds=0.2"]
    assert study.arms[1].params == {"agent": {"modalities": ["pc"]}, "batch_seconds": 0.2}


@pytest.mark.parametrize("grid, message", [
    ("{agent.alpa: [0.1]}", "arm 'N': grid option 'agent.alpa' is refused: unknown key arm "
                            "'N' params.agent.alpa"),
    ("{learning_rate: [0.1]}", "grid option 'learning_rate' is refused: unknown key"),
    ("{agent.alpha: []}", "arm 'N': grid.agent.alpha must be a non-empty list of values, "
                          "got []"),
    ("{agent.alpha: 0.1}", "grid.agent.alpha must be a non-empty list of values, got 0.1"),
    ("{}", "arm 'N': grid must be a mapping of option -> list of values, got grid={}"),
    ("[0.1]", "grid must be a mapping"),
    ("{agent.alpha.x: [1]}", "grid option 'agent.alpha.x' goes into params.agent.alpha, which "
                             "is not a mapping"),
    ("{agent.alpha: [0.1, -1]}", "arm 'N alpha=-1'"),
])
def test_a_bad_grid_is_refused_naming_it(tmp_path, grid, message):
    with pytest.raises(ConfigError) as error:
        _load(tmp_path, f"  - name: N\n    kind: neorl\n    params: {{agent: {{alpha: 0.2}}}}\n"
                        f"    grid: {grid}\n")
    assert message in str(error.value)


def test_a_grid_whose_names_clash_with_another_arm_is_refused(tmp_path):
    with pytest.raises(ConfigError, match="arm names must be distinct"):
        _load(tmp_path, "  - {name: C, kind: chase, grid: {speed: [500]}}\n"
                        "  - {name: C speed=500, kind: chase}\n")


def level_run(request):
    """A stand-in arm: every run of every bin earns ``level`` (scaled by ``scale``) reward."""
    nbins = round(request.minutes * 60 / 0.2)
    value = request.params["level"] * request.params.get("scale", 1)
    rewards = np.full((len(request.run_ids), nbins), float(value))
    return ArmResult(rewards=rewards, agent_steps_per_second=1.0, wall_seconds=0.1)


def test_plot_prints_a_table_per_grid_and_per_option(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(arms.ARM_KINDS, "level", arms.ArmKind(level_run))
    study = _load(tmp_path, "  - name: L\n    kind: level\n    grid:\n"
                            "      level: [1, 2]\n      scale: [1, 3]\n")
    out = tmp_path / "out"
    run_study(study, out, workers=1, progress=False)
    capsys.readouterr()
    plot_command(SimpleNamespace(folder=str(out), window=None))
    text = capsys.readouterr().out
    # per setting: reward per bin x 5 bins per second
    assert "| level | scale | runs | final R/s | 95 % interval |" in text
    for level, scale in [(1, 1), (1, 3), (2, 1), (2, 3)]:
        assert f"| {level} | {scale} | 2 | {5 * level * scale:.3f} | ± 0.000 |" in text
    assert "best: L level=2 scale=3 (30.000 R/s)" in text
    assert "## L: per level (mean over the grid's other options)" in text
    assert "| 1 | 2 | 10.000 | 15.000 | L level=1 scale=3 |" in text
    assert "| 2 | 2 | 20.000 | 30.000 | L level=2 scale=3 |" in text
    assert "| 1 | 2 | 7.500 | 10.000 | L level=2 scale=1 |" in text  # per scale
    assert (out / "grid.md").read_text() in text
    stored = json.loads((out / "study.json").read_text())
    assert [a["grid_point"] for a in stored["arms"]][1] == {"level": 1, "scale": 3}


def test_the_tuning_config_covers_the_tuning_table(tmp_path):
    from pathlib import Path

    study = load_study(Path(__file__).parents[2] / "configs" / "tuning.yaml")
    points = {(a.grid_of, a.params["agent"].get("alpha"), a.params["agent"].get("gamma"),
               a.params["agent"].get("epsilon")) for a in study.arms}
    # the rows of docs/tuning.md: PC+OVC at every one, PC and OVC at four
    for row in [(0.1, 0.98, 0.02), (0.1, 0.98, 0.01), (0.1, 0.95, 0.02), (0.05, 0.98, 0.02),
                (0.05, 0.98, 0.01), (0.03, 0.98, 0.02), (0.1, 0.99, 0.02), (0.05, 0.99, 0.02),
                (0.05, 0.995, 0.02)]:
        assert ("PC+OVC", *row) in points, row
    for arm in ("PC", "OVC"):
        for row in [(0.1, 0.98, 0.02), (0.05, 0.98, 0.02), (0.05, 0.99, 0.02)]:
            assert (arm, *row) in points, (arm, row)
    assert study.runs == 20 and study.minutes == 15
