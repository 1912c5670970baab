"""Saved agents, used: load them as a torchrl policy, evaluate them, watch them.

Example:
    >>> from neorl_torch.playback import load_agent  # doctest: +SKIP
    >>> agent = load_agent("results/quickstart/agents/neoRL-PC-OVC")  # every run of the arm
    >>> env = agent.make_env(seed=7)  # fresh worlds, one per run
    >>> rollout = env.rollout(500, agent, break_when_any_done=False)

Map: this module reads saved-agent files (format: :mod:`neorl_torch.train.agent_file`,
docs/agent-files.md) and builds each kind's :class:`~neorl_torch.train.saved_agent.SavedAgent`;
:mod:`~neorl_torch.playback.evaluate` is ``neorl-torch eval``,
:mod:`~neorl_torch.playback.watch` is ``neorl-torch watch`` and
:mod:`~neorl_torch.playback.video` writes its videos (the ``video`` extra). Layer 5, beside the
studies: it builds on train and the baselines.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from neorl_torch.config import shown
from neorl_torch.envs.engine import MAX_WORLD_ID
from neorl_torch.train.agent_file import AgentFileError, agent_files, read_agent_file
from neorl_torch.train.saved_agent import SavedAgent


def saved_agent_class(kind: str) -> type[SavedAgent]:
    """The :class:`SavedAgent` subclass of an arm kind."""
    from neorl_torch.baselines.dqn import SavedDQN
    from neorl_torch.baselines.linear_q import SavedLinearQ
    from neorl_torch.baselines.ppo_saved import SavedPPO
    from neorl_torch.train.neorl_saved import SavedNeoRL

    classes = {"neorl": SavedNeoRL, "dqn": SavedDQN, "linear-q": SavedLinearQ,
               "ppo": SavedPPO}
    if kind not in classes:
        raise AgentFileError(f"kind must be one of {sorted(classes)}, got kind={kind!r}")
    return classes[kind]


#: The keys of a saved config (``encoder`` only for latent neoRL agents).
CONFIG_KEYS = ("kind", "arm", "task", "params", "world", "seed", "minutes")
#: Most pixels a side of a saved encoder's images (the maze renders 64).
MAX_IMAGE_SIZE = 1024


def check_saved_config(payload: dict[str, Any]) -> None:
    """Hold a saved agent's config to the checks a study config passes (digests prove nothing).

    Whoever edits a file can recompute its digests, so the config is checked as a config file
    is: its keys, the arm's params by the kind's own validator, the world by its config class
    (size limits included), the seed and minutes; the run id and steps too.

    Raises:
        AgentFileError: naming the file, the field, its value and what is allowed.
    """
    from neorl_torch.config import ConfigError, is_number
    from neorl_torch.envs.tasks import TASKS, world_config

    path, config = payload["path"], payload["config"]

    def refuse(message: str) -> AgentFileError:
        return AgentFileError(f"agent file {path!r}: {message}")

    missing = [k for k in CONFIG_KEYS if k not in config]
    unknown = sorted(set(config) - {*CONFIG_KEYS, "encoder"}, key=str)
    if missing or unknown:
        raise refuse(f"config lacks {missing[0]!r}" if missing else
                     f"config has an unknown key {shown(unknown[0])}; allowed: {list(CONFIG_KEYS)}")
    for name, value in (("run", payload["run"]), ("steps", payload["steps"]),
                        ("config.seed", config["seed"])):
        if not isinstance(value, int) or isinstance(value, bool) or value < 0:
            raise refuse(f"{name} must be an integer >= 0, got {shown(value)}")
    if payload["run"] >= MAX_WORLD_ID:
        raise refuse(f"run must be an integer in [0, {MAX_WORLD_ID - 1}] (a world id), got "
                     f"{shown(payload['run'])}")
    for name, tensor in payload["shared"].items():
        # The shared scalars are counters (steps, calls, updates) and DQN's epsilon.
        if tensor.numel() == 1 and not tensor.is_floating_point() and int(tensor) < 0:
            raise refuse(f"shared {shown(name)} is a count and must be >= 0, got {int(tensor)}")
        if name == "epsilon" and tensor.numel() == 1 and not 0 <= float(tensor) <= 1:
            raise refuse(f"shared 'epsilon' must be a probability in [0, 1], got "
                         f"{float(tensor):g}")
    if not (is_number(config["minutes"]) and config["minutes"] > 0):
        raise refuse(f"config.minutes must be a number > 0, got {shown(config['minutes'])}")
    if not isinstance(config["arm"], str) or not config["arm"].strip():
        raise refuse(f"config.arm must be non-empty text, got {shown(config['arm'])}")
    if config["task"] not in TASKS:
        raise refuse(f"config.task must be one of {list(TASKS)}, got {shown(config['task'])}")
    task, params, world = config["task"], config["params"], config["world"]
    if not isinstance(params, dict) or not isinstance(world, dict):
        bad = "params" if not isinstance(params, dict) else "world"
        raise refuse(f"config.{bad} must be a mapping, got {shown(config[bad])}")
    try:
        built = world_config(task, world, "config.world")
        if json.loads(json.dumps(dataclasses.asdict(built))) != world:
            raise ConfigError("config.world must give every field of the world as saved")
        _validator(config["kind"])(params, "config.params", task)
    except (ConfigError, ValueError, TypeError) as error:
        raise refuse(str(error)) from None
    encoder = config.get("encoder")
    if encoder is not None:
        ok = isinstance(encoder, dict) and set(encoder) == {"image_size", "latent_dim",
                                                            "channels"}
        ok = ok and all(isinstance(v, int) and not isinstance(v, bool) and 1 <= v
                        for v in (encoder["image_size"], encoder["latent_dim"]))
        ok = ok and encoder["image_size"] <= MAX_IMAGE_SIZE and isinstance(
            encoder["channels"], list) and 1 <= len(encoder["channels"]) <= 8 and all(
            isinstance(c, int) and not isinstance(c, bool) and 1 <= c <= 1024
            for c in encoder["channels"])
        if not ok:
            raise refuse(f"config.encoder must be {{image_size: 1..{MAX_IMAGE_SIZE}, latent_dim: "
                         f">= 1, channels: 1 to 8 integers in 1..1024}}, got {shown(encoder)}")


def _validator(kind: str) -> Any:
    """The params check of a saved kind (the one its study arm passes)."""
    from neorl_torch.baselines.dqn import validate_dqn
    from neorl_torch.baselines.linear_q import validate_linear_q
    from neorl_torch.baselines.ppo import validate_ppo
    from neorl_torch.train.neorl_params import validate_neorl

    return {"neorl": validate_neorl, "dqn": validate_dqn, "linear-q": validate_linear_q,
            "ppo": validate_ppo}[kind]


def read_agents(path: str | Path | Sequence[str | Path], runs: Sequence[int] | None = None
                ) -> list[list[dict[str, Any]]]:
    """The checked payloads at ``path``, grouped by config (one group per arm), runs in order.

    Args:
        path: an agent file, a folder of them (searched recursively), or a list of files.
        runs (sequence of int, optional): keep only these run ids.
    """
    if isinstance(path, (str, Path)):
        files = agent_files(path)
    else:
        files = [Path(p) for p in path]
    groups: dict[str, list[dict[str, Any]]] = {}
    for f in files:
        payload = read_agent_file(f)
        check_saved_config(payload)
        if runs is not None and payload["run"] not in runs:
            continue
        group = groups.setdefault(payload["config_sha256"], [])
        twin = next((p for p in group if p["run"] == payload["run"]), None)
        if twin is not None:
            raise AgentFileError(
                f"agent files {twin['path']!r} and {payload['path']!r} both hold run "
                f"{payload['run']} of arm {shown(payload['config']['arm'])}; keep one"
            )
        group.append(payload)
    if not groups:
        raise AgentFileError(f"no saved agent of run(s) {list(runs or [])} at {str(path)!r}")
    return [sorted(g, key=lambda p: p["run"]) for g in groups.values()]


def load_agent(
    path: str | Path | Sequence[str | Path],
    runs: Sequence[int] | None = None,
    expect: dict[str, Any] | None = None,
    device: str = "cpu",
) -> SavedAgent:
    """Saved agents as one ready policy for the torchrl env.

    Args:
        path: an agent file, a folder of the runs of one arm, or a list of files.
        runs (sequence of int, optional): load only these runs.
        expect (dict, optional): the config the files must have been saved with (e.g. a
            study's arm); any difference is refused.
        device (str): where the agents compute (``"cpu"``; neoRL on its torch backend and DQN
            also take a CUDA device).

    Raises:
        AgentFileError: naming the file: damaged, another format version, saved for another
            config than ``expect`` or than the other files, or a state that does not fit.
    """
    groups = read_agents(path, runs)
    if len(groups) > 1:
        names = sorted({g[0]["config"].get("arm", "?") for g in groups})
        raise AgentFileError(
            f"{str(path)!r} holds agents of {len(groups)} configs (arms {names}); load one arm's "
            f"folder or file at a time"
        )
    payloads = groups[0]
    if expect is not None and payloads[0]["config"] != expect:
        changed = [
            key for key in sorted(set(expect) | set(payloads[0]["config"]))
            if expect.get(key) != payloads[0]["config"].get(key)
        ]
        raise AgentFileError(
            f"agent file {payloads[0]['path']!r} was saved for another config (differs in "
            f"{', '.join(changed)})"
        )
    return saved_agent_class(payloads[0]["config"]["kind"])(payloads, device=device)
