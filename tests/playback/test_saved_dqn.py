"""Saved DQN agents keep learning: the learner's state in the file (format version 2)."""

import dataclasses

import pytest
import torch
from tensordict.nn import TensorDictSequential

from neorl_torch.baselines import dqn
from neorl_torch.baselines.dqn import ActionRepeat, Args, DQNLearner, EpsilonGreedy
from neorl_torch.cli import main
from neorl_torch.envs.config import WaterWorldConfig
from neorl_torch.envs.torchrl_env import WaterWorldTorchEnv
from neorl_torch.playback import load_agent
from neorl_torch.playback.evaluate import evaluate
from neorl_torch.train.agent_file import make_payload, read_agent_file, write_agent_file
from neorl_torch.train.chunks import ChunkRequest

WORLD = WaterWorldConfig()
RUN_IDS = [0, 1, 2]
PARAMS = {"observation": "vector", "hidden": 16, "learning_starts": 50, "batch_size": 8,
          "train_every": 2}


def _config(params, minutes=0.2):
    return {"kind": "dqn", "arm": "test-dqn", "task": "waterworld", "params": params,
            "world": dataclasses.asdict(WORLD), "seed": 3, "minutes": minutes}


def _save(payloads, folder):
    for p in payloads:
        write_agent_file(folder / f"run_{p['run']:04d}.pt", p)
    return folder


def _batch(env, td, *policies, steps=10):
    """``steps`` env steps [R, T] acted by the first policy (the others act on the same states)."""
    out = []
    for _ in range(steps):
        acted = policies[0](td.clone())
        for other in policies[1:]:
            assert torch.equal(other(td.clone()).get("action"), acted.get("action"))
        stepped = env.step(acted)
        out.append(stepped)
        td = stepped.get("next").clone()
    common = set(out[0].keys(True, True)).intersection(*(t.keys(True, True) for t in out))
    return torch.stack([t.select(*common) for t in out], dim=1), td


def _learner_tensors(learner):
    state, shared = learner.saved_state(replay=True)
    named = {n: p.detach().clone() for n, p in learner.actor.named_parameters()}
    return {**named, **state}, shared


@pytest.mark.parametrize("extra", [{}, {"target_every": 3},
                                   {"observation": "nres", "first_layer": "lazy"},
                                   {"prioritized": True, "n_step": 3, "dueling": True},
                                   {"observation": "nres", "share_ovc": True, "n_step": 2}])
def test_a_loaded_learner_goes_on_as_the_live_one(tmp_path, extra):
    """Save mid-training (replay included), load: the next batch's updates are the same, bit for
    bit (weights, targets, Adam's moments, the replay and its sampling stream all come back;
    hard target updates keep their count; the lazy first layer's moments come back too; so do
    the priorities of a prioritized replay and the n-step decisions still waiting)."""
    params = {**PARAMS, **extra, "epsilon_start": 0.3, "epsilon_end": 0.3}
    args = Args(**params)
    torch.manual_seed(0)
    actor = dqn.make_q_network(args, WORLD, RUN_IDS, 3)
    explore = EpsilonGreedy(3, RUN_IDS)
    explore.eps = 0.3
    live = ActionRepeat(TensorDictSequential(actor, explore), args.action_repeat)
    learner = DQNLearner(args, actor, 500, 3, False, torch.device("cpu"), 50)
    env = WaterWorldTorchEnv(len(RUN_IDS), WORLD, seed=2, world_ids=RUN_IDS)
    td, step = env.reset(), 0
    for _ in range(8):  # 80 game steps: gradient steps from step 50 on
        batch, td = _batch(env, td, live)
        learner.learn(batch, step)
        step += 10
    assert learner.updates > 0
    folder = _save(dqn.dqn_payloads(live, explore, _config(params), RUN_IDS, step,
                                    learner.saved_state(replay=True)), tmp_path)
    payload = torch.load(folder / "run_0001.pt", weights_only=True)
    waiting = params.get("n_step", 1) - 1  # n-step decisions not yet in the replay
    assert payload["version"] == 2 and payload["state"]["replay.action"].shape == (16 - waiting,)
    assert ("pending.action" in payload["state"]) == bool(waiting)
    loaded = load_agent(folder)
    assert loaded.can_learn and loaded.has_replay and loaded.learner.updates == learner.updates
    for _ in range(3):
        batch, td = _batch(env, td, live, loaded)
        learner.learn(batch, step)
        loaded.learn(batch)
        step += 10
    got, got_shared = _learner_tensors(loaded.learner)
    want, want_shared = _learner_tensors(learner)
    assert sorted(got) == sorted(want)
    for name in want:
        assert torch.equal(got[name], want[name]), name
    for name in want_shared:
        assert torch.equal(got_shared[name], want_shared[name]), name


@pytest.mark.parametrize(("lean", "extra"), [(True, {}), (False, {}),
                                           (True, {"observation": "nres", "first_layer": "lazy"}),
                                           (True, {"observation": "nres", "share_ovc": True,
                                                   "n_step": 3, "dueling": True}),
                                           (False, {"prioritized": True, "dueling": True})])
def test_a_saved_chunk_keeps_learning_in_eval(tmp_path, lean, extra, capsys):
    """Both loops save what continued learning needs; eval with learning moves the weights,
    without learning it does not; the file reads with weights_only=True."""
    request = ChunkRequest(arm="DQN", kind="dqn", params={**PARAMS, **extra}, run_ids=[0, 1],
                           seed=3, minutes=0.1, save_agents=True, save_replay=lean)
    result = dqn.run(request, lean=lean)
    folder = _save(result.agents, tmp_path / "agents")
    payload = torch.load(folder / "run_0000.pt", weights_only=True)
    state, shared = payload["state"], payload["shared"]
    assert payload["version"] == 2 and int(shared["updates"]) > 0
    assert float(shared["adam.step"]) == int(shared["updates"])
    names = [n for n in state if n.startswith("module.")]
    assert names and all(f"target.{n}" in state and f"adam.exp_avg_sq.{n}" in state
                         for n in names)
    assert any(not torch.equal(state[n], state[f"target.{n}"]) for n in names)  # soft updates
    assert ("replay.state" in state) == lean  # the lean run saved its replay, the other not
    if lean:
        waiting = extra.get("n_step", 1) - 1  # n-step decisions not yet in the replay
        # 300 steps / 5
        assert state["replay.state"].shape == (60 - waiting, WORLD.observation_size)
    for learning in (False, True):
        agent = load_agent(folder)
        before = {n: p.detach().clone() for n, p in agent.network.named_parameters()}
        result = evaluate(agent, minutes=0.05, seed=5, learning=learning)
        assert result.learning == learning
        changed = [n for n, p in agent.network.named_parameters()
                   if not torch.equal(p, before[n])]
        assert bool(changed) == learning, (learning, changed)
    assert main(["eval", str(folder), "--minutes", "0.05"]) == 0
    out = capsys.readouterr().out
    assert ", learning:" in out and "note:" not in out
    if lean and not extra:  # watch learns too, from a few steps per frame (whole decisions)
        from neorl_torch.playback.watch import watch

        agent = load_agent(folder)
        before = agent.learner.updates
        assert watch(agent, tmp_path / "dqn.gif", seconds=0.6, fps=10, grid=8) == 6
        assert agent.learner.updates == before + 30 // PARAMS["train_every"]


def test_a_version_1_file_loads_and_acts_without_learning(tmp_path, capsys):
    request = ChunkRequest(arm="DQN", kind="dqn", params=PARAMS, run_ids=[0], seed=3,
                           minutes=0.05, save_agents=True)
    new = dqn.run(request).agents[0]
    keep = ("module.", "held.")
    old = make_payload(new["config"], 0, new["steps"],
                       {k: v for k, v in new["state"].items() if k.startswith(keep)},
                       {k: new["shared"][k] for k in ("epsilon", "explore_calls",
                                                       "repeat_calls")})
    old["version"] = 1
    path = tmp_path / "run_0000.pt"
    torch.save(old, path)
    assert read_agent_file(path)["version"] == 1
    agent = load_agent(path)
    assert not agent.can_learn
    assert main(["eval", str(path), "--minutes", "0.05"]) == 0
    out = capsys.readouterr().out
    assert "note:" in out and "version 1" in out and "without learning" in out
    assert "not learning" in out


def test_a_saved_maze_agent_keeps_learning_in_eval_and_watch(tmp_path):
    """The water maze's pixels agent (the Collector loop, terminal reaches, uint8 images)."""
    from neorl_torch.envs.watermaze import WaterMazeConfig
    from neorl_torch.playback.watch import watch

    params = {"observation": "pixels", "learning_starts": 50, "batch_size": 8,
              "train_every": 2}
    request = ChunkRequest(arm="DQN pixels", kind="dqn", params=params, run_ids=[0, 1],
                           seed=3, minutes=0.05, world=WaterMazeConfig(), task="watermaze",
                           save_agents=True, save_replay=True)
    folder = _save(dqn.run(request).agents, tmp_path / "agents")
    state = torch.load(folder / "run_0001.pt", weights_only=True)["state"]
    assert state["replay.state"].dtype == torch.uint8 and state["replay.state"].shape == (
        30, 1, 32, 32)
    agent = load_agent(folder)
    before = {n: p.detach().clone() for n, p in agent.network.named_parameters()}
    evaluate(agent, minutes=0.02, seed=5, learning=True)
    assert any(not torch.equal(p, before[n]) for n, p in agent.network.named_parameters())
    updates = agent.learner.updates
    assert watch(agent, tmp_path / "maze.gif", seconds=0.4, fps=5, grid=6) == 2
    assert agent.learner.updates == updates + 20 // params["train_every"]
