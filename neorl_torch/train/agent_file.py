"""Saved agents: one file per run, tensors and plain values only, versioned and checked.

A saved agent is what a learning arm (neoRL, DQN, linear Q) knew at the end of one run, plus the
config that builds it. The file is a :func:`torch.save` of a plain dict that
``torch.load(path, weights_only=True)`` reads (no pickled classes):

- ``format`` (str): ``"neorl-torch agent"``; ``version`` (int): :data:`VERSION` (version 1
  files, whose DQN agents lack the learner state, are read too);
- ``config`` (dict, JSON-able): ``kind`` (``"neorl"``, ``"dqn"``, ``"linear-q"`` or
  ``"ppo"``), ``arm`` (its name), ``task`` (``"waterworld"`` or ``"watermaze"``), ``params``
  (the arm's parameters as a study config gives them), ``world`` (every field of the world
  config), ``seed`` (the arm's seed) and ``minutes`` (game minutes learned);
- ``config_sha256`` (str): SHA-256 of the config as canonical JSON;
- ``run`` (int): the run's id; ``steps`` (int): game steps it learned;
- ``state`` (dict str -> Tensor): the run's own learned tensors, without the run dimension;
- ``shared`` (dict str -> Tensor): tensors the runs of a batch share (counters, an encoder);
- ``state_sha256`` (str): SHA-256 over the names, dtypes, shapes and bytes of every tensor of
  ``state`` and ``shared``, so a damaged file is told from a good one;
- ``versions`` (dict str -> str): the library versions that wrote it (for people; not checked).

docs/agent-files.md describes the format for people; :func:`read_agent_file` checks every part
and raises :class:`AgentFileError` naming the file and what is wrong.
"""

from __future__ import annotations

import hashlib
import io
import json
import pickle
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from neorl_torch.config import shown
from neorl_torch.files import refused_pickle_detail, write_atomically

#: The ``format`` entry of every saved agent.
FORMAT = "neorl-torch agent"
#: The format version this code writes.
VERSION = 2
#: The format versions this code reads: version 1 is version 2 without a DQN agent's learner
#: state (its target networks, Adam's moments, counters and replay): such agents act only.
READ_VERSIONS = (1, 2)
#: Arm kinds that save agents.
KINDS = ("neorl", "dqn", "linear-q", "ppo")
#: File name of run r's agent in an ``agents/`` folder.
RUN_FILE = "run_{run:04d}.pt"


class AgentFileError(ValueError):
    """A saved-agent file is damaged, from another version, or does not fit what was asked."""


def config_digest(config: Mapping[str, Any]) -> str:
    """SHA-256 of a JSON-able config as canonical JSON (sorted keys)."""
    return hashlib.sha256(json.dumps(config, sort_keys=True).encode()).hexdigest()


def state_digest(state: Mapping[str, torch.Tensor], shared: Mapping[str, torch.Tensor]) -> str:
    """SHA-256 over the names, dtypes, shapes and bytes of every tensor, in name order."""
    h = hashlib.sha256()
    for part, tensors in (("state", state), ("shared", shared)):
        for name in sorted(tensors):
            t = tensors[name].detach().cpu().contiguous()
            h.update(f"{part}/{name}/{t.dtype}/{tuple(t.shape)}\n".encode())
            h.update(t.view(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


def make_payload(
    config: Mapping[str, Any],
    run: int,
    steps: int,
    state: Mapping[str, torch.Tensor],
    shared: Mapping[str, torch.Tensor] | None = None,
) -> dict[str, Any]:
    """The dict a saved-agent file holds (tensors copied to the CPU).

    Args:
        config: the JSON-able config (see the module docstring).
        run (int): the run's id.
        steps (int): game steps the run learned.
        state: the run's own tensors (without the run dimension).
        shared: tensors shared by the runs of a batch.
    """
    from neorl_torch import __version__

    config = json.loads(json.dumps(config))  # a plain, JSON-able copy (fails loudly if not)
    if config.get("kind") not in KINDS:
        raise ValueError(f"config kind must be one of {list(KINDS)}, got {config.get('kind')!r}")
    state = {k: v.detach().cpu().clone() for k, v in state.items()}
    shared = {k: v.detach().cpu().clone() for k, v in (shared or {}).items()}
    return {
        "format": FORMAT,
        "version": VERSION,
        "config": config,
        "config_sha256": config_digest(config),
        "run": int(run),
        "steps": int(steps),
        "state": state,
        "shared": shared,
        "state_sha256": state_digest(state, shared),
        "versions": {"neorl_torch": __version__, "torch": torch.__version__.split("+")[0]},
    }


def write_agent_file(path: str | Path, payload: Mapping[str, Any]) -> Path:
    """Write a payload of :func:`make_payload` atomically (temporary file, then rename).

    A failure (a full disk) leaves no temporary file and names ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    torch.save(dict(payload), buffer)  # in memory: a full disk fails in the write below
    return write_atomically(path, buffer.getvalue())


def read_agent_file(path: str | Path) -> dict[str, Any]:
    """Read and check a saved-agent file.

    Raises:
        AgentFileError: naming the file, when it is missing, damaged (unreadable, a digest that
            does not match), not an agent file, or from another format version.
    """
    path = Path(path)
    if not path.is_file():
        if path.exists():
            raise AgentFileError(f"agent file {str(path)!r} is not a regular file (a folder, a "
                                 f"device or a pipe), not an agent file")
        raise AgentFileError(f"agent file {str(path)!r} does not exist")
    if path.stat().st_size == 0:
        raise AgentFileError(f"agent file {str(path)!r} is empty (0 bytes), not an agent file")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as error:
        raise AgentFileError(
            f"agent file {str(path)!r} holds pickled Python objects "
            f"({refused_pickle_detail(error)}), not an agent "
            f"file: it is not opened, since unpickling it could run any code"
        ) from None
    except Exception as error:
        cause = str(error).strip().splitlines()[0][:160] if str(error).strip() else ""
        raise AgentFileError(
            f"agent file {str(path)!r} is damaged or not an agent file (torch.load: "
            f"{type(error).__name__}: {cause})"
        ) from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise AgentFileError(
            f"{str(path)!r} is not a neorl-torch agent file (no format {FORMAT!r} entry)"
        )
    if payload.get("version") not in READ_VERSIONS:
        raise AgentFileError(
            f"agent file {str(path)!r} has format version {payload.get('version')!r}; this "
            f"neorl-torch reads versions {' and '.join(map(str, READ_VERSIONS))}"
        )
    missing = [k for k in ("config", "config_sha256", "run", "steps", "state", "shared",
                           "state_sha256") if k not in payload]
    if missing:
        raise AgentFileError(f"agent file {str(path)!r} is damaged: no {missing[0]!r} entry")
    config, state, shared = payload["config"], payload["state"], payload["shared"]
    try:
        digest = config_digest(config) if isinstance(config, dict) else None
    except (TypeError, ValueError):  # a tensor or an object in the config: not JSON
        digest = None
    if digest is None or digest != payload["config_sha256"]:
        raise AgentFileError(
            f"agent file {str(path)!r} is damaged: its config does not match its digest"
        )
    if not (isinstance(state, dict) and isinstance(shared, dict)
            and all(torch.is_tensor(t) for t in (*state.values(), *shared.values()))):
        raise AgentFileError(f"agent file {str(path)!r} is damaged: its state is not tensors")
    if state_digest(state, shared) != payload["state_sha256"]:
        raise AgentFileError(
            f"agent file {str(path)!r} is damaged: its tensors do not match their digest"
        )
    if config.get("kind") not in KINDS:
        raise AgentFileError(
            f"agent file {str(path)!r} holds kind {shown(config.get('kind'))}; allowed: "
            f"{list(KINDS)}"
        )
    for part, tensors in (("state", state), ("shared", shared)):
        for name, tensor in tensors.items():
            if (tensor.is_floating_point() or tensor.is_complex()) \
                    and not bool(torch.isfinite(tensor).all()):
                raise AgentFileError(
                    f"agent file {str(path)!r} is damaged: {part} tensor {shown(name)} holds "
                    f"NaN or infinite values; every learned value is a finite number"
                )
    payload["path"] = str(path)
    return payload


def agent_files(path: str | Path) -> list[Path]:
    """The agent files at ``path``: the file itself, or every ``run_*.pt`` under a folder."""
    path = Path(path)
    if path.is_file():
        return [path]
    if not path.is_dir():
        what = "is not a regular file (a device or a pipe)" if path.exists() else "does not exist"
        raise AgentFileError(f"agent path {str(path)!r} {what}: give an agent file or a folder "
                             f"of them")
    files = sorted(path.rglob("run_*.pt"))
    if not files:
        raise AgentFileError(f"folder {str(path)!r} holds no saved agents (run_*.pt files)")
    return files


def stack_runs(payloads: list[dict[str, Any]]) -> tuple[dict[str, torch.Tensor],
                                                        dict[str, torch.Tensor]]:
    """Batch the states of several runs of one config: ``state`` stacked on a new dim 0.

    Raises:
        AgentFileError: when the files come from other configs or their shared tensors differ.
    """
    first = payloads[0]
    for p in payloads[1:]:
        if p["config_sha256"] != first["config_sha256"]:
            raise AgentFileError(
                f"agent file {p['path']!r} was saved for another config than "
                f"{first['path']!r}; load runs of one arm together"
            )
        if sorted(p["state"]) != sorted(first["state"]) or any(
            not torch.equal(p["shared"][k], first["shared"][k]) for k in first["shared"]
        ):
            raise AgentFileError(
                f"agent file {p['path']!r} does not batch with {first['path']!r} (other "
                f"tensors or another number of steps learned)"
            )
    state = {k: torch.stack([p["state"][k] for p in payloads]) for k in first["state"]}
    return state, dict(first["shared"])


def check_fits(path: str, expected: Mapping[str, torch.Tensor],
               given: Mapping[str, torch.Tensor]) -> None:
    """Raise AgentFileError unless ``given`` has exactly the names, shapes and dtypes expected.

    ``expected`` is what the file's config builds; a mismatch means the state was saved for
    another config.
    """
    missing = sorted(set(expected) - set(given))
    extra = sorted(set(given) - set(expected))
    if missing or extra:
        raise AgentFileError(
            f"agent file {path!r} does not fit its config: "
            + (f"it lacks {missing[0]!r}" if missing else f"it has an unknown tensor {extra[0]!r}")
            + " (saved for another config?)"
        )
    for name, want in expected.items():
        got = given[name]
        if got.shape != want.shape or got.dtype != want.dtype:
            raise AgentFileError(
                f"agent file {path!r} does not fit its config: {name!r} is "
                f"{got.dtype} {list(got.shape)} where the config builds {want.dtype} "
                f"{list(want.shape)} (saved for another config?)"
            )
