"""Saved agents: file format, load_agent, eval and watch (neoRL, DQN, linear Q)."""

import dataclasses
import re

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
from neorl_torch.envs.torchrl_env import WaterWorldTorchEnv
from neorl_torch.playback import load_agent
from neorl_torch.train.agent_file import AgentFileError, read_agent_file, write_agent_file
from neorl_torch.train.config import TrainConfig
from neorl_torch.train.neorl_saved import neorl_payloads, saved_config
from neorl_torch.train.trainer import NeoRLTrainer

WORLD = WaterWorldConfig()
RUN_IDS = [0, 1, 2, 3]


def _config(kind, params, minutes=1.0, seed=3):
    return {"kind": kind, "arm": f"test-{kind}", "task": "waterworld", "params": params,
            "world": dataclasses.asdict(WORLD), "seed": seed, "minutes": minutes}


def _save(payloads, folder):
    for p in payloads:
        write_agent_file(folder / f"run_{p['run']:04d}.pt", p)
    return folder


@pytest.fixture(scope="module")
def trained_neorl(tmp_path_factory):
    """4 neoRL runs trained 1 game minute on WaterWorld, saved; and the live trainer."""
    config = TrainConfig(name="saved", runs=4, minutes=1.0, seed=3, agent=AgentConfig())
    trainer = NeoRLTrainer(config, None, tensorboard=False, progress=False)
    trainer.train()
    cfg = saved_config("neoRL", "waterworld", {}, WORLD, 3, 1.0, trainer.agent)
    folder = _save(neorl_payloads(trainer.agent, cfg, RUN_IDS, trainer.step),
                   tmp_path_factory.mktemp("neorl"))
    return trainer, folder


def _same_actions(live, loaded, steps=25, seed=11):
    """Both policies on the same states (a world driven by the live agent): same actions."""
    env = WaterWorldTorchEnv(len(RUN_IDS), WORLD, seed=seed, world_ids=RUN_IDS)
    td = env.reset()
    for t in range(steps):
        a = live(td.clone()).get("action")
        b = loaded(td.clone()).get("action")
        assert torch.equal(a, b), f"step {t}: live {a.tolist()} loaded {b.tolist()}"
        td = env.step(td.set("action", a)).get("next")


def test_neorl_save_load_acts_as_the_live_agent(trained_neorl):
    trainer, folder = trained_neorl
    loaded = load_agent(folder)
    assert loaded.run_ids == RUN_IDS and loaded.steps == trainer.step
    for name, value in trainer.agent.state_dict().items():
        assert torch.equal(loaded.policy.state_dict()[name], value), name
    # The live agent goes on from where it was saved; a second load starts from the same point.
    _same_actions(trainer.agent, loaded)


def test_file_loads_with_weights_only_and_plain_config(trained_neorl):
    import json

    _, folder = trained_neorl
    payload = torch.load(folder / "run_0002.pt", weights_only=True)
    assert payload["format"] == "neorl-torch agent" and payload["version"] == 2
    assert payload["run"] == 2 and json.loads(json.dumps(payload["config"])) == payload["config"]
    assert all(torch.is_tensor(t) for t in payload["state"].values())


def test_dqn_save_load_acts_as_the_live_agent(tmp_path):
    for observation in ("vector", "nres"):
        params = {"observation": observation, "hidden": 16, "action_repeat": 5}
        args = Args(**params)
        actor = make_q_network(args, WORLD, RUN_IDS, 3)
        with torch.no_grad():  # stands in for training: weights away from their initial values
            for p in actor.parameters():
                p.add_(torch.randn(p.shape, generator=torch.Generator().manual_seed(1)) * 0.3)
        explore = EpsilonGreedy(3, RUN_IDS)
        explore.eps = 0.2
        live = ActionRepeat(TensorDictSequential(actor, explore), 5)
        env = WaterWorldTorchEnv(len(RUN_IDS), WORLD, seed=2, world_ids=RUN_IDS)
        td = env.reset()
        for _ in range(3):  # the live policy stops mid-decision (3 of its 5 held steps)
            td = env.step(live(td)).get("next")
        folder = _save(dqn_payloads(live, explore, _config("dqn", params), RUN_IDS, 150),
                       tmp_path / observation)
        loaded = load_agent(folder)
        assert not loaded.can_learn
        _same_actions(live, loaded)


def test_linear_q_save_load_acts_as_the_live_agent(tmp_path):
    live = LinearQ(NRESFeatures(WORLD, True), 4, 0.4, 0.98, 0.05, 3, RUN_IDS)
    live.W.normal_(generator=torch.Generator().manual_seed(2))
    live.calls = 17
    folder = _save(linear_q_payloads(live, _config("linear-q", {}), RUN_IDS, 100), tmp_path)
    _same_actions(live, load_agent(folder))


def test_damaged_and_foreign_files_are_refused(trained_neorl, tmp_path):
    _, folder = trained_neorl
    data = (folder / "run_0000.pt").read_bytes()
    cut = tmp_path / "run_0000.pt"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(AgentFileError, match=re.escape(str(cut)) + ".*damaged"):
        load_agent(cut)
    # A flipped byte inside the tensors: the file still unpickles, its digest does not match.
    payload = read_agent_file(folder / "run_0001.pt")
    payload["state"]["layers.pc.weights"][123] += 1.0
    flipped = tmp_path / "flipped" / "run_0001.pt"
    flipped.parent.mkdir()
    torch.save({k: v for k, v in payload.items() if k != "path"}, flipped)
    with pytest.raises(AgentFileError, match=re.escape(str(flipped)) + ".*damaged"):
        load_agent(flipped)
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a torch file at all")
    with pytest.raises(AgentFileError, match=r"garbage\.pt"):
        load_agent(garbage)
    # Another config than expected, and a state that another config made.
    good = read_agent_file(folder / "run_0002.pt")
    other = {**good["config"], "seed": 4}
    with pytest.raises(AgentFileError, match=r"run_0002\.pt.*another config.*seed"):
        load_agent(folder / "run_0002.pt", expect=other)
    from neorl_torch.train.agent_file import make_payload

    small = {**good["config"], "params": {"agent": {"resolutions": [1, 2, 3]}}}
    swapped = tmp_path / "swapped" / "run_0002.pt"
    write_agent_file(swapped, make_payload(small, 2, good["steps"], good["state"],
                                           good["shared"]))
    with pytest.raises(AgentFileError, match=re.escape(str(swapped)) + ".*does not fit"):
        load_agent(swapped)


def test_eval_with_red_desired_catches_more_red(trained_neorl, capsys):
    _, folder = trained_neorl
    assert main(["eval", str(folder), "--minutes", "0.5", "--desire", "-1", "1",
                 "--no-learning"]) == 0
    line = capsys.readouterr().out
    green, red = (float(x) for x in re.search(r"green ([\d.]+)/s, red ([\d.]+)/s", line).groups())
    assert red > green, line
    assert "R/s (95 % interval)" in line and "not learning" in line


def test_eval_refuses_desire_for_dqn(tmp_path, capsys):
    params = {"observation": "vector", "hidden": 8}
    actor = make_q_network(Args(**params), WORLD, RUN_IDS, 3)
    explore = EpsilonGreedy(3, RUN_IDS)
    live = ActionRepeat(TensorDictSequential(actor, explore), 5)
    folder = _save(dqn_payloads(live, explore, _config("dqn", params), RUN_IDS, 0), tmp_path)
    assert main(["eval", str(folder), "--desire", "-1", "1"]) == 2
    assert "--desire re-values neoRL agents only" in capsys.readouterr().err


@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_watch_writes_a_video_of_the_requested_length(trained_neorl, tmp_path, suffix):
    from neorl_torch.playback.video import count_frames

    _, folder = trained_neorl
    out = tmp_path / f"run2{suffix}"
    assert main(["watch", str(folder), "--run", "2", "--out", str(out), "--seconds", "0.6",
                 "--fps", "10", "--grid", "16"]) == 0
    assert count_frames(out) == 6


def test_values_at_matches_the_value_map(trained_neorl):
    from neorl_torch.playback.watch import grid_points, placed_states
    from neorl_torch.train.value_map import value_map

    _, folder = trained_neorl
    loaded = load_agent(folder)
    env = loaded.make_env(5)
    state = env.reset()
    reference = value_map(loaded.policy, state, WORLD.world_size, run=1, grid=12)
    q = loaded.values_at(1, placed_states(env, state, 1, grid_points(WORLD.world_size, 12)))
    torch.testing.assert_close(q.amax(-1).view(12, 12), reference, rtol=1e-5, atol=1e-5)


STUDY = """
name: saving
runs: 2
minutes: 0.1
seed: 5
chunk_runs: 2
arms:
  - {name: neoRL, kind: neorl, params: {agent: {resolutions: [1, 3, 7]}}}
  - {name: linear Q, kind: linear-q}
  - {name: DQN, kind: dqn, params: {observation: vector, hidden: 8}}
  - {name: random, kind: random}
"""


def test_study_saves_agents_and_runs_stay_the_same(tmp_path):
    import numpy as np

    from neorl_torch.studies.runner import plan_jobs, run_study
    from neorl_torch.studies.spec import load_study

    path = tmp_path / "saving.yaml"
    path.write_text(STUDY + "save_agents: true\nsave_replay: true\n")
    run_study(load_study(path), tmp_path / "with", workers=1, progress=False)
    path.write_text(STUDY)
    run_study(load_study(path), tmp_path / "without", workers=1, progress=False)
    for folder in ("neoRL", "linear-Q", "DQN", "random"):
        for run in (0, 1):
            a = np.load(tmp_path / "with" / "runs" / folder / f"run_{run:04d}.npz")
            b = np.load(tmp_path / "without" / "runs" / folder / f"run_{run:04d}.npz")
            for key in ("rewards", "green", "red"):
                assert np.array_equal(a[key], b[key]), (folder, run, key)
    agents = tmp_path / "with" / "agents"
    assert sorted(p.name for p in agents.iterdir()) == ["DQN", "linear-Q", "neoRL"]
    assert not (tmp_path / "without" / "agents").exists()
    for folder, kind in (("neoRL", "neorl"), ("linear-Q", "linear-q"), ("DQN", "dqn")):
        agent = load_agent(agents / folder)
        assert (agent.kind, agent.run_ids, agent.steps) == (kind, [0, 1], 300)
    assert load_agent(agents / "DQN").has_replay  # save_replay: true
    # Resuming: nothing to do; a missing or damaged agent file sends its run back.
    path.write_text(STUDY + "save_agents: true\n")
    study = load_study(path)
    assert plan_jobs(study, tmp_path / "with", workers=1)[0] == []
    (agents / "linear-Q" / "run_0001.pt").write_bytes(b"damaged")
    jobs, done = plan_jobs(study, tmp_path / "with", workers=1)
    assert [(j.arm.name, j.run_ids) for j in jobs] == [("linear Q", [1])] and done == 7
    # The same study without save_agents finds nothing to do in that folder.
    path.write_text(STUDY)
    assert [j.arm.name for j in plan_jobs(load_study(path), tmp_path / "with", 1)[0]] == []


def test_train_saves_every_run(tmp_path, capsys):
    config = tmp_path / "tiny.yaml"
    config.write_text("name: tiny\nruns: 2\nminutes: 0.05\nseed: 1\nagent: {resolutions: [1, 3]}\n")
    out = tmp_path / "out"
    assert main(["train", "--config", str(config), "--out", str(out), "--no-progress"]) == 0
    agent = load_agent(out / "agents")
    assert agent.kind == "neorl" and agent.run_ids == [0, 1] and agent.steps == 150
    assert "agents:" in capsys.readouterr().out
