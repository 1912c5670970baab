"""Every command the docs show exists and parses, and every entry point among them runs.

The README and docs/*.md show ``neorl-torch ...`` and ``python -m neorl_torch...`` commands, in
code blocks and inline. Each one must name a known entry point and parse with the options it is
shown with (placeholders such as CONFIG or FOLDER filled in); each entry point then runs once,
as a subprocess, at tiny sizes (one run, a few game seconds, output in a temporary folder).
"""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

#: Where a command begins: the ``neorl-torch`` command (or the venv's) or a package module.
_START = re.compile(r"^(?:\.venv/bin/)?(neorl-torch|python -m neorl_torch[\w.]*)(?=\s|$)")
#: Placeholders of the docs and what the parse check puts there.
_PLACEHOLDERS = {"CONFIG": "configs/quickstart.yaml", "<config>": "configs/quickstart.yaml",
                 "<that subset>": "configs/quickstart.yaml", "FOLDER": "results/x",
                 "<folder>": "results/x", "<study>": "x", "<arm>": "x", "<name>": "x"}


def documented_commands() -> list[tuple[str, str]]:
    """``(where, command)`` for every command the docs show (a command's own line or span)."""
    found = []
    for path in DOCS:
        text = path.read_text()
        spans = []
        for block in re.findall(r"^```[a-z]*\n(.*?)^```", text, flags=re.M | re.S):
            block = block.replace("\\\n", " ")  # continuation lines
            spans += [line.split("  #")[0].strip() for line in block.splitlines()]
        prose = re.sub(r"^```.*?^```", "", text, flags=re.M | re.S)
        # an inline span may wrap onto the next line, never across a blank one
        spans += [" ".join(s.split()) for s in re.findall(r"`([^`\n]+(?:\n[^`\n]+)?)`", prose)]
        found += [(path.name, s) for s in spans if _START.match(s)]
    return found


def _argv(command: str) -> tuple[str, list[str]]:
    """The entry point (``neorl-torch study``, ``python -m MODULE``) and its arguments."""
    for placeholder, value in _PLACEHOLDERS.items():
        command = command.replace(placeholder, value)
    command = re.split(r"\s[>|]\s", command)[0]  # a redirection or pipe after it
    command = re.sub(r"\[[^\]]*\]", "", command).replace("...", " ")  # optional parts, ellipses
    words = shlex.split(command)
    if words[0].endswith("neorl-torch"):
        return (f"neorl-torch {words[1]}" if len(words) > 1 else "neorl-torch"), words[1:]
    return f"python -m {words[2]}", words[3:]


class _Parsed(Exception):
    """Raised by the stand-ins of the entry points' work: the arguments parsed."""


def _parse(entry: str, argv: list[str], monkeypatch) -> None:
    """Parse ``argv`` as ``entry`` does, doing none of its work; raise SystemExit if refused."""
    def parsed(*args, **kwargs):
        raise _Parsed

    if entry.startswith("neorl-torch"):
        from neorl_torch import cli

        for name in ("_train", "_study", "_plot", "_compare", "_eval", "_watch"):
            monkeypatch.setattr(cli, name, parsed)
        main = cli.main
    elif entry == "python -m neorl_torch.envs.maze_encoder":
        from neorl_torch.envs import maze_encoder

        monkeypatch.setattr(maze_encoder, "train_encoder", parsed)
        main = maze_encoder.main
    elif entry == "python -m neorl_torch.envs.shipped_encoder":
        from neorl_torch.envs import shipped_encoder

        monkeypatch.setattr(shipped_encoder, "rebuild", parsed)
        monkeypatch.setattr(shipped_encoder, "shipped_encoder_file", parsed)
        main = shipped_encoder.main
    elif entry.startswith("python -m neorl_torch.baselines."):
        from neorl_torch.baselines import dqn, linear_q, ppo, scripted

        module = {"dqn": dqn, "linear_q": linear_q, "ppo": ppo,
                  "scripted": scripted}[entry.split(".")[-1]]
        monkeypatch.setattr(module, "run_script", parsed)
        main = module.main
    elif entry == "python -m neorl_torch.docs_configs":
        assert argv == [], "docs_configs takes no arguments"
        return
    else:
        pytest.fail(f"{entry} is no entry point this test knows; add it to RUNS")
    with pytest.raises(_Parsed):
        main(argv)


def test_the_docs_show_commands_of_every_kind():
    entries = {_argv(command)[0] for _, command in documented_commands()}
    assert {"neorl-torch train", "neorl-torch study", "neorl-torch plot", "neorl-torch eval",
            "neorl-torch watch", "python -m neorl_torch.baselines.dqn"} <= entries


#: Commands the prose names rather than shows ("`neorl-torch study` saves ..."): not parsed.
NAMED_ONLY = {"neorl-torch train", "neorl-torch study", "neorl-torch plot", "neorl-torch eval",
              "neorl-torch watch", "neorl-torch compare", "neorl-torch train --config",
              "neorl-torch plot --window A-B"}


@pytest.mark.parametrize("where, command", documented_commands(),
                         ids=[f"{w}: {c[:60]}" for w, c in documented_commands()])
def test_a_documented_command_parses(where, command, monkeypatch):
    if command in NAMED_ONLY:
        return
    entry, argv = _argv(command)
    _parse(entry, argv, monkeypatch)


def _neorl_torch() -> list[str]:
    script = Path(sys.executable).with_name("neorl-torch")
    return [str(script)] if script.exists() else [sys.executable, "-m", "neorl_torch.cli"]


#: One tiny run of each entry point, in order ({tmp}: the test's folder; later ones read what
#: earlier ones wrote).
RUNS = {
    "neorl-torch train": "train --config configs/pc-ovc.yaml --runs 1 --minutes 0.05 "
                         "--out {tmp}/train --no-progress",
    "neorl-torch eval": "eval {tmp}/train/agents --minutes 0.05",
    "neorl-torch watch": "watch {tmp}/train/agents --run 0 --out {tmp}/run0.gif --seconds 0.2 "
                         "--grid 8",
    "neorl-torch study": "study configs/quickstart.yaml --runs 1 --minutes 0.05 --workers 1 "
                         "--out {tmp}/study --no-progress",
    "neorl-torch plot": "plot {tmp}/study --window 0-0.05",
    "neorl-torch compare": "compare {tmp}/study --window 0-0.05 --out {tmp}/compared",
    "python -m neorl_torch.baselines.dqn": "--runs 1 --minutes 0.05",
    "python -m neorl_torch.baselines.linear_q": "--runs 1 --minutes 0.05",
    "python -m neorl_torch.baselines.ppo": "--runs 1 --minutes 0.05",
    "python -m neorl_torch.baselines.scripted": "--policy chase --runs 1 --minutes 0.05",
    "python -m neorl_torch.envs.maze_encoder": "--out {tmp}/encoder.pt --epochs 1 "
                                               "--num-worlds 1 --steps-per-world 20",
    "python -m neorl_torch.envs.shipped_encoder": "--check",
    "python -m neorl_torch.docs_configs": "",
}


def test_every_documented_entry_point_has_a_run():
    entries = {_argv(command)[0] for _, command in documented_commands()}
    assert entries <= set(RUNS), f"documented but never run here: {sorted(entries - set(RUNS))}"


def _run(entry: str, tmp_path: Path) -> subprocess.CompletedProcess:
    args = shlex.split(RUNS[entry].format(tmp=tmp_path))
    if entry.startswith("neorl-torch"):
        command = _neorl_torch() + args
    else:
        command = [sys.executable, "-m", entry.split()[-1], *args]
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, f"{' '.join(command)} failed:\n{done.stdout}\n{done.stderr}"
    return done


@pytest.mark.slow
def test_train_eval_and_watch_run(tmp_path):
    trained = _run("neorl-torch train", tmp_path)
    assert "final proficiency" in trained.stdout
    assert sorted(p.name for p in (tmp_path / "train" / "agents").iterdir()) == ["run_0000.pt"]
    assert "R/s" in _run("neorl-torch eval", tmp_path).stdout
    _run("neorl-torch watch", tmp_path)
    assert (tmp_path / "run0.gif").stat().st_size > 0


@pytest.mark.slow
def test_study_and_plot_run(tmp_path):
    _run("neorl-torch study", tmp_path)
    arms = sorted(p.name for p in (tmp_path / "study" / "runs").iterdir())
    assert len(arms) == 6 and "chase" in arms
    _run("neorl-torch plot", tmp_path)
    assert (tmp_path / "study" / "windows.md").exists()
    _run("neorl-torch compare", tmp_path)
    assert any((tmp_path / "compared").iterdir())


@pytest.mark.slow
def test_the_dqn_script_runs(tmp_path):
    assert "final proficiency" in _run("python -m neorl_torch.baselines.dqn", tmp_path).stdout


@pytest.mark.slow
@pytest.mark.parametrize("entry", ["python -m neorl_torch.baselines.linear_q",
                                   "python -m neorl_torch.baselines.ppo",
                                   "python -m neorl_torch.baselines.scripted"])
def test_the_cheap_baseline_scripts_run(entry, tmp_path):
    assert "final proficiency" in _run(entry, tmp_path).stdout


@pytest.mark.slow
def test_the_encoder_scripts_run(tmp_path):
    assert "saved to" in _run("python -m neorl_torch.envs.maze_encoder", tmp_path).stdout
    assert (tmp_path / "encoder.pt").exists()
    assert "(as recorded)" in _run("python -m neorl_torch.envs.shipped_encoder", tmp_path).stdout


@pytest.mark.slow
def test_the_config_reference_script_runs(tmp_path):
    written = _run("python -m neorl_torch.docs_configs", tmp_path).stdout
    assert written == (ROOT / "docs" / "configs.md").read_text()
