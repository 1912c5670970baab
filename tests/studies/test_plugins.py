"""Issue 26: arm kinds from outside the package (import paths, entry points), scored own loops."""

from __future__ import annotations

import re
import sys
import textwrap
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from neorl_torch.cli import main
from neorl_torch.config import ConfigError
from neorl_torch.envs.torchrl_env import WaterWorldTorchEnv
from neorl_torch.studies import arms
from neorl_torch.studies.arm_api import ARM_API_VERSION, ENTRY_POINT_GROUP, ChunkCost
from neorl_torch.studies.runner import run_study
from neorl_torch.studies.runs import read_run, run_path
from neorl_torch.studies.spec import load_study
from neorl_torch.train.chunks import ChunkRequest
from neorl_torch.train.scored_env import ScoredEnv, ScoredRuns, ScoredVectorEnv

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"


@pytest.fixture(autouse=True)
def fresh_kinds(monkeypatch):
    """Every test starts with no outside kind loaded, examples/ importable."""
    monkeypatch.syspath_prepend(str(EXAMPLES))
    arms.clear_kind_cache()
    yield
    arms.clear_kind_cache()


def _study(tmp_path: Path, arms_yaml: str, runs: int = 2, minutes: float = 0.05,
           extra: str = "") -> Path:
    path = tmp_path / "s.yaml"
    path.write_text(f"name: s\nruns: {runs}\nminutes: {minutes}\nseed: 5\n{extra}arms:\n"
                    + textwrap.indent(arms_yaml, "  "))
    return path


def _module(tmp_path: Path, name: str, source: str) -> None:
    """A module ``name`` in a folder on sys.path."""
    (tmp_path / f"{name}.py").write_text(textwrap.dedent(source))
    sys.modules.pop(name, None)


# ---------------------------------------------------------------------- an import-path kind
def test_an_import_path_kind_runs_in_a_study_and_resumes(tmp_path):
    config = _study(tmp_path, '- {name: sector Q, kind: "my_arm:SectorQ", params: {alpha: 0.2}}\n'
                    "- {name: random, kind: random}\n")
    study = load_study(config)
    out = tmp_path / "out"
    rows = run_study(study, out, workers=1, progress=False)
    assert [row["arm"] for row in rows] == ["sector Q", "random"]
    arm = study.arms[0]
    files = [read_run(run_path(out, arm, r), _fingerprint(study, arm), 15) for r in range(2)]
    assert all(f is not None and f["rewards"].shape == (15,) for f in files)
    assert files[0]["green"].shape == (15,)  # catches per 0.2 s batch, as the built-ins'
    # a second run finds every run file and runs nothing
    jobs, done = _plan(study, out)
    assert jobs == [] and done == 4


def _fingerprint(study, arm):
    from neorl_torch.studies.runs import arm_fingerprint

    return arm_fingerprint(study, arm)


def _plan(study, out):
    from neorl_torch.studies.runner import plan_jobs

    return plan_jobs(study, out, workers=1)


def test_run_r_of_an_outside_kind_is_the_same_in_any_chunk():
    def chunk(run_ids):
        return arms.run_chunk(ChunkRequest(arm="q", kind="my_arm:SectorQ", params={},
                                           run_ids=run_ids, seed=11, minutes=0.1))

    together, alone = chunk([0, 1, 2]), chunk([2])
    np.testing.assert_array_equal(together.rewards[2], alone.rewards[0])
    np.testing.assert_array_equal(together.green[2], alone.green[0])
    assert not np.array_equal(together.rewards[0], together.rewards[2])  # runs differ


def test_an_outside_kind_logs_the_built_in_tags_and_reports_progress():
    seen = []
    result = arms.run_chunk(ChunkRequest(arm="q", kind="my_arm:SectorQ", params={}, run_ids=[0, 1],
                                         seed=1, minutes=0.1, keep_logs=True,
                                         progress=seen.append))
    scalars = [r for r in result.logs if r[0] == "scalars"]
    assert [r[2] for r in scalars] == list(range(10, 301, 10))  # a point per 0.2 s, game steps
    assert {"charts/proficiency", "charts/green_per_s", "charts/red_per_s",
            "time/agent_steps_per_s"} <= set(scalars[0][1])
    rate = result.rewards.sum(axis=1).mean() / 6.0  # R/s over the 6 game seconds
    logged = np.mean([r[1]["charts/proficiency"] for r in scalars])
    assert logged == pytest.approx(rate)
    assert seen == sorted(seen) and seen[-1] == pytest.approx(0.1) and len(seen) >= 2
    hparams = next(r for r in result.logs if r[0] == "hparams")[1]
    assert hparams["kind"] == "my_arm:SectorQ" and hparams["alpha"] == 0.1


def test_an_import_path_kind_through_the_cli_in_two_workers(tmp_path, monkeypatch):
    # The CLI in this process (a subprocess of its own would add one more start of torch to
    # the two workers'); the workers are fresh spawned processes that must import the kind.
    config = _study(tmp_path, '- {name: sector Q, kind: "my_arm:SectorQ"}\n', runs=2,
                    extra="chunk_runs: 1\n")
    out = tmp_path / "out"
    monkeypatch.setenv("PYTHONPATH", str(EXAMPLES))
    assert main(["study", str(config), "--out", str(out), "--workers", "2", "--no-progress"]) == 0
    assert "| sector Q | 2 | 0.05 |" in (out / "summary.md").read_text()
    # one log run per study run and one per arm, however the runs were chunked
    logs = sorted(p.parent.name for p in (out / "tb" / "sector-Q").rglob("events.out.tfevents.*"))
    assert logs == ["mean", "run_0000", "run_0001"]


# ---------------------------------------------------------------------- entry points
def _dist(folder: Path, name: str, lines: str) -> None:
    """A tiny installed distribution: a dist-info folder with entry points, on sys.path."""
    info = folder / f"{name.replace('-', '_')}-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[{ENTRY_POINT_GROUP}]\n{lines}\n")


def test_a_kind_registered_by_an_installed_package_runs_by_name(tmp_path, monkeypatch):
    _dist(tmp_path / "site", "mypkg", "sector-q = my_arm:SectorQ")
    monkeypatch.syspath_prepend(str(tmp_path / "site"))
    arms.clear_kind_cache()
    assert "sector-q" in arms.registered_names()
    study = load_study(_study(tmp_path, "- {name: Q, kind: sector-q}\n", runs=1))
    rows = run_study(study, tmp_path / "out", workers=1, progress=False)
    assert rows[0]["arm"] == "Q" and rows[0]["runs"] == 1
    assert type(arms.resolve_kind("sector-q")).__name__ == "SectorQ"


def test_two_packages_registering_one_name_are_refused(tmp_path, monkeypatch):
    _dist(tmp_path / "site", "pkg-a", "q = my_arm:SectorQ")
    _dist(tmp_path / "site", "pkg-b", "q = other_module:Q")
    monkeypatch.syspath_prepend(str(tmp_path / "site"))
    arms.clear_kind_cache()
    with pytest.raises(ConfigError, match=re.escape(
            "arm 'A': kind 'q' is registered by more than one package under entry-point group "
            "'neorl_torch.arms': pkg-a (my_arm:SectorQ), pkg-b (other_module:Q)")):
        load_study(_study(tmp_path, "- {name: A, kind: q}\n"))


def test_the_built_in_kinds_are_the_package_s_own_entry_points():
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    declared = project["entry-points"][ENTRY_POINT_GROUP]
    missing = sorted(set(arms.ARM_KINDS) - set(declared))
    assert not missing, "add to pyproject.toml's [project.entry-points.\"neorl_torch.arms\"]: " + \
        "; ".join(f'{k} = "neorl_torch.studies.arms:BUILTIN.{k.replace("-", "_")}"'
                  for k in missing)
    for name, value in declared.items():
        loaded = arms.load_object(value, f"entry point {name}")
        if name in arms.ARM_KINDS:
            assert loaded is arms.ARM_KINDS[name]
        assert arms.check_arm_kind(loaded, name, value).api_version == ARM_API_VERSION
    assert declared["sb3"] == "neorl_torch.studies.sb3_arm:SB3"  # an entry point only


def test_an_installed_built_in_resolves_through_its_entry_point(monkeypatch):
    from importlib.metadata import entry_points

    if "dqn" not in entry_points(group=ENTRY_POINT_GROUP).names:
        pytest.skip("the package's metadata is not installed (pip install -e .)")
    loaded = []
    real = arms.load_object
    monkeypatch.setattr(arms, "load_object", lambda path, where: loaded.append(path) or
                        real(path, where))
    assert arms.resolve_kind("dqn") is arms.ARM_KINDS["dqn"]
    assert loaded == ["neorl_torch.studies.arms:BUILTIN.dqn"]


# ---------------------------------------------------------------------- refusals
BAD_KINDS = {
    "no module": ("no_such_module_26:Arm",
                  "arm 'A': kind 'no_such_module_26:Arm': module 'no_such_module_26' does not "
                  "import (No module named 'no_such_module_26'); is it installed, or its folder "
                  "on PYTHONPATH"),
    "no object": ("my_arm:NoSuchArm",
                  "arm 'A': kind 'my_arm:NoSuchArm': module 'my_arm' has no 'NoSuchArm'"),
    "not a path": ("my_arm:Sector Q", "arm 'A': kind 'my_arm:Sector Q' is not an import path; "
                   "write 'package.module:object'"),
    "unknown name": ("no-such-kind", "arm 'A': kind must be one of ["),
    "raises on import": ("broken_26:Arm", "arm 'A': kind 'broken_26:Arm': importing module "
                         "'broken_26' raised RuntimeError: no licence server"),
    "no run": ("plugins_26:NoRun", "arm 'A': kind 'plugins_26:NoRun' (import path) is not an "
               "arm kind: it has no run"),
    "a function": ("plugins_26:train", "arm 'A': kind 'plugins_26:train' (import path) is not "
                   "an arm kind: it has no api_version and no run"),
    "run takes nothing": ("plugins_26:RunNoArgs", "arm 'A': kind 'plugins_26:RunNoArgs' (import "
                          "path): run must be callable as run(request) with one ChunkRequest, "
                          "got run()"),
    "api version 2": ("plugins_26:Version2", "arm 'A': kind 'plugins_26:Version2' (import path) "
                      "states api_version=2; this neorl-torch runs arm kinds of api_version 1"),
    "no api version": ("plugins_26:NoVersion", "arm 'A': kind 'plugins_26:NoVersion' (import "
                       "path) is not an arm kind: it has no api_version"),
    "validate takes two": ("plugins_26:ValidateTwo", "arm 'A': kind 'plugins_26:ValidateTwo' "
                           "(import path): validate must be callable as validate(params, where, "
                           "task), got validate(params, where)"),
    "cost not a ChunkCost": ("plugins_26:CostNumber", "arm 'A': kind 'plugins_26:CostNumber': "
                             "cost(params) must return a ChunkCost, got float 3.0"),
    "class needs arguments": ("plugins_26:NeedsArgs", "arm 'A': kind 'plugins_26:NeedsArgs' "
                              "(import path) is a class that cannot be made without arguments"),
}

PLUGINS = """
    from neorl_torch.studies.arm_api import ArmKind

    def train(env):
        pass

    class NoRun:
        api_version = 1

    class NoVersion:
        def run(self, request):
            pass

    class RunNoArgs:
        api_version = 1
        def run(self):
            pass

    class Version2:
        api_version = 2
        def run(self, request):
            pass

    class ValidateTwo:
        api_version = 1
        def run(self, request):
            pass
        def validate(self, params, where):
            pass

    class CostNumber:
        api_version = 1
        def run(self, request):
            pass
        def cost(self, params):
            return 3.0

    class NeedsArgs:
        api_version = 1
        def __init__(self, size):
            pass
        def run(self, request):
            pass

    FINE = ArmKind(run=lambda request: None)
"""


@pytest.mark.parametrize("case", list(BAD_KINDS))
def test_a_kind_that_does_not_load_or_fit_is_refused_before_any_chunk(case, tmp_path,
                                                                       monkeypatch):
    _module(tmp_path, "plugins_26", PLUGINS)
    _module(tmp_path, "broken_26", "raise RuntimeError('no licence server')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    kind, message = BAD_KINDS[case]
    with pytest.raises(ConfigError, match=re.escape(message)) as error:
        load_study(_study(tmp_path, f'- {{name: A, kind: "{kind}"}}\n'))
    assert str(error.value).startswith(f"{tmp_path / 's.yaml'}: arm 'A")  # names the file too


def test_an_arm_kind_dataclass_from_outside_fits(tmp_path, monkeypatch):
    _module(tmp_path, "plugins_26", PLUGINS)
    monkeypatch.syspath_prepend(str(tmp_path))
    assert arms.resolve_kind("plugins_26:FINE").api_version == ARM_API_VERSION


def test_a_refused_kind_exits_2_with_one_line(tmp_path, capsys):
    config = _study(tmp_path, '- {name: A, kind: "my_arm:NoSuchArm"}\n')
    assert main(["study", str(config), "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("\n") == 1
    assert "arm 'A': kind 'my_arm:NoSuchArm': module 'my_arm' has no 'NoSuchArm'" in err
    assert not (tmp_path / "out" / "runs").exists()


def test_an_outside_kind_s_params_are_checked_by_its_validate(tmp_path):
    with pytest.raises(ConfigError, match=re.escape(
            "arm 'A' params.alpha must be a number in (0, 1], got 2")):
        load_study(_study(tmp_path, '- {name: A, kind: "my_arm:SectorQ", params: {alpha: 2}}\n'))


def test_an_outside_kind_s_cost_sizes_its_chunks():
    assert arms.chunk_cost("my_arm:SectorQ", {}) == ChunkCost(fixed=0.0, per_run=2.0, max_runs=10)


# ---------------------------------------------------------------------- the scored env
class ScriptedWorld(gym.Env):
    """A stand-in world whose rewards are given: reward[t] at step t, catches to match."""

    observation_space = gym.spaces.Box(-1, 1, (1,))
    action_space = gym.spaces.Discrete(4)

    def __init__(self, rewards):
        self.rewards = rewards
        self.t = 0
        self.seeds = []

    def reset(self, *, seed=None, options=None):
        self.seeds.append(seed)
        return np.zeros(1, np.float32), {}

    def step(self, action):
        r = self.rewards.get(self.t, 0.0)
        self.t += 1
        info = {"green_caught": int(r > 0), "red_caught": int(r < 0)}
        return np.zeros(1, np.float32), r, False, False, info


def _request(run_ids, minutes=0.01, **kwargs):
    return ChunkRequest(arm="own", kind="own", params={}, run_ids=run_ids, seed=3,
                        minutes=minutes, **kwargs)


def test_the_scored_env_bins_known_rewards_by_hand():
    # 0.01 game min = 0.6 s = 30 steps = 3 bins of 10 steps. Run 0: +1 at steps 3 and 12, -1 at
    # step 25, +1 at step 31 (past the budget: not scored). Run 1: +1 at steps 9 and 10.
    progress = []
    scores = ScoredRuns(_request([4, 7]), {"lr": 0.5})
    scores.request.progress = progress.append
    worlds = [ScriptedWorld({3: 1.0, 12: 1.0, 25: -1.0, 31: 1.0}),
              ScriptedWorld({9: 1.0, 10: 1.0})]
    envs = [ScoredEnv(world, scores, i) for i, world in enumerate(worlds)]
    for env, world in zip(envs, worlds, strict=True):
        env.reset(seed=123)
        env.reset()
        for _ in range(40):
            env.step(0)
        assert world.seeds == [3, None]  # the first reset seeds the world with the arm's seed
    assert scores.steps.tolist() == [30, 30]
    result = scores.result()
    np.testing.assert_array_equal(result.rewards, [[1, 1, -1], [1, 1, 0]])
    np.testing.assert_array_equal(result.green, [[1, 1, 0], [1, 1, 0]])
    np.testing.assert_array_equal(result.red, [[0, 0, 1], [0, 0, 0]])
    assert progress == [pytest.approx(0.01)]  # reported every 0.05 game minutes, and at the end


def test_a_run_that_stops_early_has_no_result():
    scores = ScoredRuns(_request([0, 1]))
    env = ScoredEnv(ScriptedWorld({}), scores, 1)
    env.reset()
    for _ in range(12):
        env.step(0)
    with pytest.raises(RuntimeError, match=re.escape(
            "arm 'own': every run must play 30 game steps (0.01 game minutes) before its "
            "result, got run 0: 0 steps, run 1: 12 steps")):
        scores.result()


def test_scored_runs_refuse_the_water_maze():
    from neorl_torch.envs.tasks import world_config

    with pytest.raises(ConfigError, match="runs on task 'waterworld' only, got task='watermaze'"):
        ScoredRuns(_request([0], task="watermaze", world=world_config("watermaze")))


def _creeps_of_built_in(run_ids, seed, actions):
    env = WaterWorldTorchEnv(len(run_ids), seed=seed, world_ids=run_ids)
    td = env.reset()
    seen = [td["creep_position"].numpy().copy()]
    for a in actions:
        td["action"] = torch.as_tensor(a)
        td = env.step(td)["next"]
        seen.append(td["creep_position"].numpy().copy())
    return np.stack(seen, axis=1)  # [R, N + 1, C, 2]


def test_the_scored_worlds_are_the_built_in_arms_worlds():
    run_ids, seed, N = [4, 7, 9], 3, 200
    actions = np.random.default_rng(0).integers(0, 4, size=(N, 3))
    built_in = _creeps_of_built_in(run_ids, seed, actions)
    scores = ScoredRuns(_request(run_ids))
    for i in range(3):
        env = scores.env(i)
        obs, _ = env.reset(seed=999)  # the learner's seed does not pick the world
        seen = [obs[4:].reshape(-1, 5)[:, :2]]
        for a in actions[:, i]:
            obs, *_ = env.step(int(a))
            seen.append(obs[4:].reshape(-1, 5)[:, :2])
        np.testing.assert_array_equal(np.stack(seen), built_in[i])
    vector = ScoredRuns(_request(run_ids)).vector_env()
    obs, _ = vector.reset(seed=999)
    seen = [obs[:, 4:].reshape(3, -1, 5)[..., :2]]
    for a in actions:
        obs, *_ = vector.step(a)
        seen.append(obs[:, 4:].reshape(3, -1, 5)[..., :2])
    np.testing.assert_array_equal(np.stack(seen, axis=1), built_in)
    # and the rewards: a random arm's run r against the same actions in the scored env
    assert not np.array_equal(built_in[0], built_in[1])


def test_the_scored_vector_env_bins_as_the_single_envs():
    run_ids = [0, 5]
    actions = np.random.default_rng(1).integers(0, 4, size=(60, 2))
    single = ScoredRuns(_request(run_ids, minutes=0.02))
    for i in range(2):
        env = single.env(i)
        env.reset()
        rewards = [env.step(int(a))[1] for a in actions[:, i]]
        by_hand = np.asarray(rewards).reshape(6, 10).sum(axis=1)  # 6 bins of 10 steps
        np.testing.assert_array_equal(single._reward[i].reshape(6, 10).sum(axis=1), by_hand)
    vector = ScoredRuns(_request(run_ids, minutes=0.02))
    env = vector.vector_env()
    assert isinstance(env, ScoredVectorEnv)
    env.reset()
    for a in actions:
        env.step(a)
    np.testing.assert_array_equal(vector.result().rewards, single.result().rewards)


# ---------------------------------------------------------------------- the sb3 kind
SB3_PPO = {"algorithm": "PPO", "algorithm_kwargs": {"n_steps": 16, "batch_size": 16,
                                                    "n_epochs": 1}}


def test_the_sb3_kind_trains_ppo_and_dqn_and_run_r_is_the_same_in_any_chunk():
    pytest.importorskip("stable_baselines3")

    def chunk(params, run_ids):
        return arms.run_chunk(ChunkRequest(arm="sb3", kind="sb3", params=params, run_ids=run_ids,
                                           seed=2, minutes=0.05))

    together, alone = chunk(SB3_PPO, [0, 1]), chunk(SB3_PPO, [1])
    assert together.rewards.shape == (2, 15) and together.green.shape == (2, 15)
    np.testing.assert_array_equal(together.rewards[1], alone.rewards[0])
    dqn = chunk({"algorithm": "DQN", "observation": "nres", "action_repeat": 2,
                 "algorithm_kwargs": {"buffer_size": 500, "learning_starts": 20}}, [0])
    assert dqn.rewards.shape == (1, 15)


@pytest.mark.parametrize(("params", "message"), [
    ({"algorithm": "SAC"}, "arm 'A' params: Stable-Baselines3 refuses SAC('MlpPolicy', **{}) on "
                           "WaterWorld: AssertionError: The algorithm only supports"),
    ({"algorithm": "PPOO"}, "arm 'A' params.algorithm must be one of ['A2C', 'DDPG', 'DQN', "
                            "'PPO', 'SAC', 'TD3'] (Stable-Baselines3 "),
    ({"algorithm": "PPO", "algorithm_kwargs": {"n_stepz": 8}},
     "arm 'A' params: Stable-Baselines3 refuses PPO('MlpPolicy', **{'n_stepz': 8}) on "
     "WaterWorld: TypeError: "),
    ({"algorithm": "PPO", "observation": "pixels"},
     "arm 'A' params.observation must be one of ['vector', 'nres'], got 'pixels'"),
    ({"algorithm": "PPO", "action_repeat": 3},
     "arm 'A' params.action_repeat must be one of [1, 2, 5, 10]"),
    ({"policy": "MlpPolicy"}, "arm 'A' params.algorithm is required"),
])
def test_the_sb3_kind_refuses_bad_params_before_any_run(params, message, tmp_path):
    pytest.importorskip("stable_baselines3")
    import yaml

    arm = yaml.safe_dump([{"name": "A", "kind": "sb3", "params": params}])
    with pytest.raises(ConfigError, match=re.escape(message)):
        load_study(_study(tmp_path, arm))


def test_the_sb3_kind_takes_the_activation_by_name_and_refuses_an_unknown_one(tmp_path):
    pytest.importorskip("stable_baselines3")
    from neorl_torch.envs.config import WaterWorldConfig
    from neorl_torch.envs.waterworld import WaterWorldEnv
    from neorl_torch.studies import sb3_arm

    params = {**sb3_arm.DEFAULTS, "algorithm": "PPO", "algorithm_kwargs": {
        "n_steps": 16, "batch_size": 16,
        "policy_kwargs": {"net_arch": {"pi": [8], "vf": [8]}, "activation_fn": "ReLU"}}}
    world = WaterWorldConfig()
    env = sb3_arm.learner_env(WaterWorldEnv(config=world), params, world)
    model = sb3_arm.make_model(params, env, 0, "arm 'A' params")
    layers = [type(m) for m in model.policy.mlp_extractor.policy_net]
    assert layers == [torch.nn.Linear, torch.nn.ReLU]  # SB3's default would be Tanh
    assert params["algorithm_kwargs"]["policy_kwargs"]["activation_fn"] == "ReLU"  # not mutated
    arm = ("- {name: A, kind: sb3, params: {algorithm: PPO, algorithm_kwargs: "
           "{policy_kwargs: {activation_fn: Relu}}}}\n")
    with pytest.raises(ConfigError, match=re.escape(
            "arm 'A' params.algorithm_kwargs.policy_kwargs.activation_fn must name a torch.nn "
            "activation such as ReLU or Tanh, got 'Relu'")):
        load_study(_study(tmp_path, arm))


def test_the_sb3_kind_without_sb3_names_the_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)  # import fails
    with pytest.raises(ConfigError, match=re.escape(
            "arm 'A' params: kind 'sb3' needs Stable-Baselines3, an optional extra of "
            "neorl-torch: pip install 'neorl-torch[sb3]'")):
        load_study(_study(tmp_path, "- {name: A, kind: sb3, params: {algorithm: PPO}}\n"))


def test_a_study_of_an_outside_kind_plots_without_its_module(tmp_path, monkeypatch, capsys):
    # `neorl-torch plot` reads the run files alone: the learner's code need not be installed.
    config = _study(tmp_path, '- {name: sector Q, kind: "my_arm:SectorQ"}\n', runs=1)
    run_study(load_study(config), tmp_path / "out", workers=1, progress=False)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p != str(EXAMPLES)])
    monkeypatch.delitem(sys.modules, "my_arm")
    arms.clear_kind_cache()
    capsys.readouterr()
    assert main(["plot", str(tmp_path / "out")]) == 0
    assert "| sector Q | 1 | 0.05 |" in capsys.readouterr().out
    with pytest.raises(ConfigError, match="module 'my_arm' does not import"):
        load_study(config)  # running it again needs the module
