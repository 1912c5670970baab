"""Issue 23, section 3: ``eval`` and ``watch`` refuse every bad file and flag with exit 2.

Each case is one of the issue's reproductions: agent-file errors (they exited 0), agent files
whose digests match but whose contents are wrong (a field changed and ``config_sha256`` /
``state_sha256`` recomputed: tracebacks, a 16 TB allocation, a hang), and flags that were not
checked. Every one must give exit 2 and one line naming the file, field or flag, without a
traceback.
"""

from __future__ import annotations

import dataclasses

import pytest
import torch
from tensordict.nn import TensorDictSequential

from neorl_torch.agent.config import AgentConfig
from neorl_torch.baselines.dqn import (
    ActionRepeat,
    Args,
    EpsilonGreedy,
    dqn_payloads,
    make_q_network,
)
from neorl_torch.baselines.linear_q import LinearQ, NRESFeatures, linear_q_payloads
from neorl_torch.cli import main
from neorl_torch.envs.config import WaterWorldConfig
from neorl_torch.train.agent_file import config_digest, state_digest, write_agent_file
from neorl_torch.train.config import TrainConfig
from neorl_torch.train.neorl_saved import neorl_payloads, saved_config
from neorl_torch.train.trainer import NeoRLTrainer

WORLD = WaterWorldConfig()


def _config(kind, params):
    return {"kind": kind, "arm": kind, "task": "waterworld", "params": params,
            "world": dataclasses.asdict(WORLD), "seed": 3, "minutes": 0.3}


@pytest.fixture(scope="module")
def agents(tmp_path_factory):
    """One saved run of each learning kind (untrained: the files' form is what matters)."""
    root = tmp_path_factory.mktemp("agents")
    config = TrainConfig(name="neo", runs=1, minutes=0.1, seed=3,
                         agent=AgentConfig(modalities=["pc"], resolutions=[2, 3]))
    trainer = NeoRLTrainer(config, None, tensorboard=False, progress=False)
    params = {"agent": {"modalities": ["pc"], "resolutions": [2, 3]}}
    neo = neorl_payloads(trainer.agent, saved_config("neo", "waterworld", params, WORLD, 3, 0.1,
                                                     trainer.agent), [0], 0)[0]
    args = Args(hidden=16)
    explore = EpsilonGreedy(3, [0])
    live = ActionRepeat(TensorDictSequential(make_q_network(args, WORLD, [0], 3), explore), 5)
    dqn = dqn_payloads(live, explore, _config("dqn", {"hidden": 16}), [0], 0)[0]
    lq = linear_q_payloads(LinearQ(NRESFeatures(WORLD, True), 4, 0.4, 0.98, 0.05, 3, [0]),
                           _config("linear-q", {}), [0], 0)[0]
    files = {}
    for name, payload in (("neo", neo), ("dqn", dqn), ("lq", lq)):
        files[name] = write_agent_file(root / name / "run_0000.pt", payload)
    return files


def _run(capsys, argv):
    capsys.readouterr()
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err
    return code, err


def _refused(capsys, argv, *expected):
    code, err = _run(capsys, argv)
    assert code == 2, (code, err)
    assert "Traceback" not in err and err.count("\n") == 1, err
    for text in expected:
        assert text in err, err
    return err


def _edited(src, tmp_path, edit):
    """A copy of an agent file with ``edit(payload)`` applied and both digests recomputed."""
    payload = torch.load(src, weights_only=True)
    edit(payload)
    if isinstance(payload.get("config"), dict):
        try:
            payload["config_sha256"] = config_digest(payload["config"])
        except TypeError:  # a tensor in the config: no digest can match it
            pass
    if isinstance(payload.get("state"), dict) and isinstance(payload.get("shared"), dict):
        payload["state_sha256"] = state_digest(payload["state"], payload["shared"])
    path = tmp_path / "run_0000.pt"
    torch.save(payload, path)
    return path


def _set(*keys_value):
    *keys, value = keys_value

    def edit(payload):
        node = payload
        for key in keys[:-1]:
            node = node[key]
        node[keys[-1]] = value
    return edit


def test_agent_file_errors_exit_2(agents, tmp_path, capsys):
    (tmp_path / "zero.pt").write_bytes(b"")
    _refused(capsys, ["eval", tmp_path / "zero.pt"], "zero.pt", "empty")
    _refused(capsys, ["eval", tmp_path / "missing.pt"], "missing.pt")
    _refused(capsys, ["eval", agents["neo"], "--run", "99"], "run(s) [99]")
    (tmp_path / "empty").mkdir()
    _refused(capsys, ["eval", tmp_path / "empty"], "holds no saved agents")
    _refused(capsys, ["watch", agents["neo"].parents[1], "--run", "0", "--out",
                      tmp_path / "v.gif"], "3 configs")
    raw = agents["neo"].read_bytes()
    (tmp_path / "cut.pt").write_bytes(raw[: len(raw) // 2])
    _refused(capsys, ["eval", tmp_path / "cut.pt"], "cut.pt", "damaged")


EDITS = {
    "config without world": ("neo", lambda p: p["config"].pop("world"), "config lacks 'world'"),
    "a neoRL state labelled dqn": ("neo", _set("config", "kind", "dqn"),
                                   "unknown key config.params.agent"),
    "a neoRL state labelled linear-q": ("neo", _set("config", "kind", "linear-q"),
                                        "unknown key config.params.agent"),
    "dqn hidden -1": ("dqn", _set("config", "params", {"hidden": -1}),
                      "config.params.hidden must be an integer in [1, 16384], got -1"),
    "observation pixels on WaterWorld": ("dqn", _set("config", "params",
                                                     {"observation": "pixels"}), "'pixels'"),
    "an unknown param": ("lq", _set("config", "params", {"colour": 1}),
                         "unknown key config.params.colour"),
    "an unknown world key": ("neo", lambda p: p["config"]["world"].update(colour=1),
                             "config.world.colour"),
    "num_creeps -1": ("neo", lambda p: p["config"]["world"].update(num_creeps=-1),
                      "num_creeps must be an integer in [1, 1000], got num_creeps=-1"),
    "num_creeps 10**7": ("neo", lambda p: p["config"]["world"].update(num_creeps=10**7),
                         "num_creeps=10000000"),
    "steps_per_second 0": ("neo", lambda p: p["config"]["world"].update(steps_per_second=0),
                           "steps_per_second"),
    "run -1": ("neo", _set("run", -1), "run must be an integer >= 0, got -1"),
    "run 'x'": ("neo", _set("run", "x"), "run must be an integer >= 0, got 'x'"),
    "shared {}": ("neo", _set("shared", {}), "_steps_taken"),
    "resolutions [1000]": ("neo", lambda p: p["config"]["params"]["agent"].update(
        resolutions=[1000]), "resolutions must be at most 64 tiles a side, got 1000"),
    "NaN weights": ("neo", lambda p: p["state"]["layers.pc.weights"].fill_(float("nan")),
                    "'layers.pc.weights' holds NaN or infinite values"),
    "inf DQN weights": ("dqn", lambda p: next(iter(p["state"].values())).fill_(float("inf")),
                        "NaN or infinite"),
    "NaN epsilon": ("dqn", lambda p: p["shared"].__setitem__(
        "epsilon", torch.tensor(float("nan"), dtype=torch.float64)), "'epsilon' holds NaN"),
    "NaN desire": ("neo", lambda p: p["state"]["desire_by_kind"].fill_(float("nan")),
                   "'desire_by_kind' holds NaN"),
    "negative steps": ("neo", _set("steps", -5), "steps must be an integer >= 0, got -5"),
    "seed negative": ("lq", _set("config", "seed", -1), "config.seed must be an integer >= 0"),
    "minutes NaN": ("lq", _set("config", "minutes", float("nan")), "config.minutes"),
    "task unknown": ("lq", _set("config", "task", "evil"), "config.task must be one of"),
    # H5a's own pass (not in the issue):
    "run past the world ids": ("neo", _set("run", 2**40), "run must be an integer in [0, 1048575]"),
    "a negative counter": ("lq", lambda p: p["shared"].__setitem__("calls", torch.tensor(-1)),
                           "shared 'calls' is a count and must be >= 0, got -1"),
    "epsilon 5": ("dqn", lambda p: p["shared"].__setitem__(
        "epsilon", torch.tensor(5.0, dtype=torch.float64)), "'epsilon' must be a probability"),
    "dqn hidden 10**9": ("dqn", _set("config", "params", {"hidden": 10**9}),
                         "config.params.hidden must be an integer in [1, 16384], got 1000000000"),
    "dqn depth 10**6": ("dqn", _set("config", "params", {"depth": 10**6}), "depth"),
    "a tensor in the config": ("neo", _set("config", "arm", torch.zeros(1)),
                               "its config does not match its digest"),
}


@pytest.mark.parametrize("case", list(EDITS))
def test_an_agent_file_whose_digests_match_but_contents_are_wrong_is_refused(
        agents, tmp_path, capsys, case):
    kind, edit, expected = EDITS[case]
    path = _edited(agents[kind], tmp_path, edit)
    _refused(capsys, ["eval", path, "--minutes", "0.01"], f"agent file {str(path)!r}", expected)


def test_two_files_holding_one_run_are_named(agents, tmp_path, capsys):
    import shutil

    for name in ("run_0000.pt", "run_0001.pt"):
        shutil.copy(agents["neo"], tmp_path / name)
    _refused(capsys, ["eval", tmp_path], "both hold run 0")


def test_a_pickled_agent_file_is_named_without_torch_advice(tmp_path, capsys):
    path = tmp_path / "run_0000.pt"
    torch.save({"format": "neorl-torch agent", "x": WORLD}, path)  # a pickled dataclass
    err = _refused(capsys, ["eval", path], "holds pickled Python objects")
    assert "weights_only=False" not in err and "trust" not in err


def _watch(agents, tmp_path, *flags, kind="neo"):
    return ["watch", agents[kind], "--run", "0", "--out", tmp_path / "v.gif", *flags]


FLAGS = {
    "eval --minutes 0": (["eval", "{neo}", "--minutes", "0"], "--minutes"),
    "eval --minutes -1": (["eval", "{neo}", "--minutes", "-1"], "--minutes"),
    "eval --minutes nan": (["eval", "{neo}", "--minutes", "nan"], "--minutes nan"),
    "eval --minutes inf": (["eval", "{neo}", "--minutes", "inf"], "--minutes inf"),
    "eval --desire nan nan": (["eval", "{neo}", "--desire", "nan", "nan"], "--desire"),
    "eval --seed -1": (["eval", "{neo}", "--seed", "-1"], "--seed"),
    "eval --run -3": (["eval", "{neo}", "--run", "-3"], "--run"),
    "eval --device nonsense": (["eval", "{neo}", "--device", "nonsense"], "'nonsense'"),
    "eval --device cuda:99": (["eval", "{dqn}", "--device", "cuda:99"], "--device cuda:99"),
    "eval --desire on DQN": (["eval", "{dqn}", "--desire", "1", "-1"], "neoRL agents only"),
    "watch --seconds 0": (["watch", "{neo}", "--seconds", "0"], "--seconds"),
    "watch --fps nan": (["watch", "{neo}", "--fps", "nan"], "--fps nan"),
    "watch --fps 1e9": (["watch", "{neo}", "--fps", "1e9"], "--fps"),
    "watch too many frames": (["watch", "{neo}", "--seconds", "5000", "--fps", "100"],
                              "500,000 frames"),
    "watch --grid 0": (["watch", "{neo}", "--grid", "0"], "--grid"),
    "watch --grid -5": (["watch", "{neo}", "--grid", "-5"], "--grid"),
    "watch --grid 100000": (["watch", "{neo}", "--grid", "100000"], "[1, 200]"),
    "watch linear-q --desire 1 -1": (["watch", "{lq}", "--desire", "1", "-1"],
                                     "holds a linear-q agent"),
    # H5a's own pass:
    "eval --desire 1e308 (past float32)": (["eval", "{neo}", "--desire", "1e308", "1"],
                                           "--desire must be two numbers"),
    "watch no frame": (["watch", "{neo}", "--fps", "0.001", "--seconds", "1"], "makes no frame"),
}


@pytest.mark.parametrize("case", list(FLAGS))
def test_a_bad_playback_flag_is_refused_before_anything_runs(agents, tmp_path, capsys, case):
    argv, expected = FLAGS[case]
    argv = [str(agents[a[1:-1]]) if a.startswith("{") else a for a in argv]
    if argv[0] == "watch":
        argv[2:2] = ["--run", "0", "--out", str(tmp_path / "v.gif")]
    _refused(capsys, argv, expected)
    assert not (tmp_path / "v.gif").exists()
