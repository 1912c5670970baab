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

from collections.abc import Sequence
from pathlib import Path
from typing import Any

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
        if runs is not None and payload["run"] not in runs:
            continue
        groups.setdefault(payload["config_sha256"], []).append(payload)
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
