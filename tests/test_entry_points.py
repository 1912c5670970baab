"""Every command the docs show exists and parses, and every entry point among them runs.

The README and docs/*.md show ``neorl-torch ...`` and ``python -m neorl_torch...`` commands, in
code blocks and inline. Each one must name a known entry point and parse with the options it is
shown with (placeholders such as CONFIG or FOLDER filled in); each entry point then runs once,
at tiny sizes (one run, a few game seconds, output in a temporary folder), all of them one after
another in one fresh subprocess (``python -m`` through runpy, ``neorl-torch`` through the
installed script).
"""

from __future__ import annotations

import json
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
    elif entry == "python -m neorl_torch.gymnav":
        from neorl_torch.gymnav import study

        monkeypatch.setattr(study, "run", parsed)
        main = study.main
    elif entry == "python -m neorl_torch.studies.desire_switch":
        from neorl_torch.studies import desire_switch

        monkeypatch.setattr(desire_switch, "study_table", parsed)
        main = desire_switch.main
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


def _neorl_torch() -> Path | None:
    """The installed ``neorl-torch`` script (None where the package is not installed)."""
    script = Path(sys.executable).with_name("neorl-torch")
    return script if script.exists() else None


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
    "python -m neorl_torch.gymnav": "--env mountain-car --runs 1 --episodes 1 --switch-episodes 0 "
                                    "--arms linear-q --max-episode-steps 50 --out {tmp}/gymnav",
    # Its measure needs a study with desire switches, minutes long: tests/studies/
    # test_desire_switch.py runs it on one; here the entry point and its parser.
    "python -m neorl_torch.studies.desire_switch": "--help",
}

#: Runs the entry points one after another in one fresh process, as their commands would: a
#: ``python -m MODULE`` through runpy (what ``-m`` does), a ``neorl-torch`` command through the
#: installed script itself. One process, not one per command: each would spend most of its time
#: importing torch and loading the compiled kernels. Each run's exit status, stdout and stderr
#: go to a JSON file; a failing run does not stop the ones after it.
DRIVER = r"""
import contextlib, io, json, runpy, sys, traceback
runs, script, out = json.loads(sys.argv[1]), sys.argv[2], sys.argv[3]
results = {}
for entry, args in runs:
    stdout, stderr = io.StringIO(), io.StringIO()
    code = 0
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        try:
            if entry.startswith("neorl-torch"):
                sys.argv = [script or "neorl-torch", *args]
                if script:
                    runpy.run_path(script, run_name="__main__")
                else:
                    runpy.run_module("neorl_torch.cli", run_name="__main__", alter_sys=True)
            else:
                sys.argv = [entry.split()[-1], *args]
                runpy.run_module(entry.split()[-1], run_name="__main__", alter_sys=True)
        except SystemExit as exit:
            code = exit.code if isinstance(exit.code, int) else (0 if exit.code is None else 1)
        except BaseException:
            traceback.print_exc()
            code = 1
    results[entry] = {"returncode": code, "stdout": stdout.getvalue(),
                      "stderr": stderr.getvalue()}
    with open(out, "w") as handle:
        json.dump(results, handle)
"""


@pytest.fixture(scope="module")
def ran(tmp_path_factory) -> tuple[dict[str, dict], Path]:
    """Every entry point of RUNS run once, in order, in one subprocess: (results, folder)."""
    tmp = tmp_path_factory.mktemp("entry-points")
    runs = [(entry, shlex.split(args.format(tmp=tmp))) for entry, args in RUNS.items()]
    script = _neorl_torch()
    out = tmp / "results.json"
    subprocess.run([sys.executable, "-c", DRIVER, json.dumps(runs), str(script or ""), str(out)],
                   cwd=ROOT, capture_output=True, text=True, timeout=300 * len(runs))
    results = json.loads(out.read_text()) if out.exists() else {}
    return results, tmp


def _stdout(ran, entry: str) -> str:
    """The stdout of ``entry``'s run, after checking that it ran and exited 0."""
    results, _ = ran
    assert entry in results, f"{entry} never ran (the driver stopped before it)"
    done = results[entry]
    assert done["returncode"] == 0, f"{entry} {RUNS[entry]} failed:\n{done['stdout']}\n" \
                                    f"{done['stderr']}"
    return done["stdout"]


def test_every_documented_entry_point_has_a_run():
    entries = {_argv(command)[0] for _, command in documented_commands()}
    assert entries <= set(RUNS), f"documented but never run here: {sorted(entries - set(RUNS))}"


def test_the_installed_command_is_there():
    assert _neorl_torch() is not None, "the neorl-torch script is not installed beside python"


@pytest.mark.slow
def test_train_eval_and_watch_run(ran):
    _, tmp = ran
    assert "final proficiency" in _stdout(ran, "neorl-torch train")
    assert sorted(p.name for p in (tmp / "train" / "agents").iterdir()) == ["run_0000.pt"]
    assert "R/s" in _stdout(ran, "neorl-torch eval")
    _stdout(ran, "neorl-torch watch")
    assert (tmp / "run0.gif").stat().st_size > 0


@pytest.mark.slow
def test_study_and_plot_run(ran):
    _, tmp = ran
    _stdout(ran, "neorl-torch study")
    arms = sorted(p.name for p in (tmp / "study" / "runs").iterdir())
    assert len(arms) == 6 and "chase" in arms
    _stdout(ran, "neorl-torch plot")
    assert (tmp / "study" / "windows.md").exists()
    _stdout(ran, "neorl-torch compare")
    assert any((tmp / "compared").iterdir())


@pytest.mark.slow
@pytest.mark.parametrize("entry", ["python -m neorl_torch.baselines.dqn",
                                   "python -m neorl_torch.baselines.linear_q",
                                   "python -m neorl_torch.baselines.ppo",
                                   "python -m neorl_torch.baselines.scripted"])
def test_the_baseline_scripts_run(entry, ran):
    assert "final proficiency" in _stdout(ran, entry)


@pytest.mark.slow
def test_the_encoder_scripts_run(ran):
    _, tmp = ran
    assert "saved to" in _stdout(ran, "python -m neorl_torch.envs.maze_encoder")
    assert (tmp / "encoder.pt").exists()
    assert "(as recorded)" in _stdout(ran, "python -m neorl_torch.envs.shipped_encoder")


@pytest.mark.slow
def test_the_config_reference_script_runs(ran):
    written = _stdout(ran, "python -m neorl_torch.docs_configs")
    assert written == (ROOT / "docs" / "configs.md").read_text()
