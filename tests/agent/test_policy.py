"""The neoRL agent (docs/design.md, "TD learning of the OVFs", "Behaviour from desire") as a torchrl
policy on WaterWorld: reproducible per run, greedy on desire-weighted OVFs, learning without reward,
and desire switched at once."""

from __future__ import annotations

import copy
import re

import pytest
import torch
from ovf_helpers import BACKENDS, one_numba_thread  # noqa: F401 (an autouse fixture)
from tensordict import TensorDict
from torchrl.envs.utils import step_mdp

from neorl_torch import keys
from neorl_torch.agent.ovf import numba_available
from neorl_torch.agent.policy import ACTION_VALUE, NeoRLAgent
from neorl_torch.envs import ACTION_DIRECTIONS, KIND_GREEN, KIND_RED, WaterWorldConfig
from neorl_torch.envs.torchrl_env import WaterWorldTorchEnv
from neorl_torch.nres.modalities import ObjectVectorCells, PlaceCells

N, S, E, W = range(4)  # actions: N (-y), S (+y), E (+x), W (-x)
WORLD = 250.0
RADIUS = 12.0


def pc_ovc(num_creeps: int = 3):
    return [PlaceCells(WORLD), ObjectVectorCells(WORLD, num_creeps)]


def run_and_learn(env, agent, chunks: int, steps: int) -> TensorDict:
    """Act and learn in turns, as a training loop does; returns the whole trajectory [R, T]."""
    td = env.reset()
    rollouts = []
    for _ in range(chunks):
        rollout = env.rollout(steps, agent, auto_reset=False, tensordict=td,
                              break_when_any_done=False)
        agent.learn(rollout)
        rollouts.append(rollout)
        td = step_mdp(rollout[..., -1])
    return torch.cat(rollouts, dim=1)


def random_policy(seed: int):
    generator = torch.Generator().manual_seed(seed)

    def policy(td):
        td.set(keys.ACTION, torch.randint(0, 4, td.batch_size, generator=generator))
        return td

    return policy


def hand_state(agent, creeps, kinds) -> TensorDict:
    """A world state [R] made by hand, nothing caught, no reset."""
    agent = torch.tensor(agent, dtype=torch.float32)
    creeps = torch.tensor(creeps, dtype=torch.float32)
    R, C = creeps.shape[:2]
    return TensorDict(
        {
            keys.AGENT_POSITION: agent,
            keys.AGENT_VELOCITY: torch.zeros(R, 2),
            keys.CREEP_POSITION: creeps,
            keys.CREEP_KIND: torch.tensor(kinds),
            keys.CAUGHT: torch.zeros(R, C, dtype=torch.bool),
            keys.CONTACT_POSITION: creeps.clone(),
            keys.BOARD_RESET: torch.zeros(R, dtype=torch.bool),
        },
        batch_size=[R],
    )


def env_state(env: WaterWorldTorchEnv) -> TensorDict:
    """The env's current worlds as a root tensordict (after placing bodies by hand)."""
    engine = env.engine
    B, C = engine.num_worlds, engine.num_creeps
    creeps = torch.from_numpy(engine.creep_position).float()
    kinds = torch.from_numpy(engine.creep_kind)
    return TensorDict(
        {
            keys.OBSERVATION: torch.from_numpy(engine.observation()),
            keys.AGENT_POSITION: torch.from_numpy(engine.agent_position).float(),
            keys.AGENT_VELOCITY: torch.from_numpy(engine.agent_velocity).float(),
            keys.CREEP_POSITION: creeps,
            keys.CREEP_VELOCITY: torch.from_numpy(engine.creep_velocity).float(),
            keys.CREEP_KIND: kinds,
            keys.CAUGHT: torch.zeros(B, C, dtype=torch.bool),
            keys.CONTACT_POSITION: creeps.clone(),
            keys.CONTACT_KIND: kinds.clone(),
            keys.BOARD_RESET: torch.zeros(B, dtype=torch.bool),
            keys.DONE: torch.zeros(B, 1, dtype=torch.bool),
            keys.TERMINATED: torch.zeros(B, 1, dtype=torch.bool),
        },
        batch_size=[B],
    )


def weights_of(agent: NeoRLAgent) -> dict[str, torch.Tensor]:
    return {name: layer.weights.clone() for name, layer in agent.layers.items()}


def assert_same_weights(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> None:
    assert a.keys() == b.keys()
    for name in a:
        assert torch.equal(a[name], b[name]), name


# ---------------------------------------------------------------------------------------------
# A torchrl policy
# ---------------------------------------------------------------------------------------------


def test_agent_drives_an_env_rollout_with_actions_in_0_to_3():
    env = WaterWorldTorchEnv(3, seed=0)
    agent = NeoRLAgent(pc_ovc(), num_runs=3, seed=0)
    rollout = env.rollout(25, agent, break_when_any_done=False)
    assert rollout.batch_size == (3, 25)
    action = rollout[keys.ACTION]
    assert action.dtype == torch.long and action.min() >= 0 and action.max() <= 3
    assert rollout[ACTION_VALUE].shape == (3, 25, 4)
    stats = agent.learn(rollout)
    assert stats.transitions == 25 and set(stats.abs_td_error) == {"pc", "ovc"}
    assert all(layer.weights.abs().sum() > 0 for layer in agent.layers.values())


def test_agent_feeds_a_collector_batch_to_learn():
    from torchrl.collectors import Collector

    env = WaterWorldTorchEnv(2, seed=0)
    agent = NeoRLAgent(pc_ovc(), num_runs=2, seed=0)
    collector = Collector(env, agent, frames_per_batch=2 * 20, total_frames=2 * 40,
                          auto_register_policy_transforms=False, track_traj_ids=False)
    batches = 0
    for batch in collector:
        assert batch.batch_size == (2, 20)
        agent.learn(batch)
        batches += 1
    collector.shutdown()
    assert batches == 2


def test_same_seed_gives_same_actions_and_weights():
    def run(agent_seed):
        env = WaterWorldTorchEnv(2, seed=3)
        agent = NeoRLAgent(pc_ovc(), num_runs=2, epsilon=0.2, seed=agent_seed)
        return run_and_learn(env, agent, chunks=2, steps=30)[keys.ACTION], weights_of(agent)

    actions, weights = run(7)
    again, weights_again = run(7)
    other, _ = run(8)
    assert torch.equal(actions, again)
    assert_same_weights(weights, weights_again)
    assert not torch.equal(actions, other)


@pytest.mark.parametrize("backend", BACKENDS)
def test_run_r_of_a_batch_behaves_exactly_as_run_r_alone(backend):
    R, r = 3, 1

    def agent_for(num_runs, run_ids):
        return NeoRLAgent(pc_ovc(), num_runs, epsilon=0.2, seed=5, run_ids=run_ids,
                          backend=backend)

    batch_agent, alone_agent = agent_for(R, None), agent_for(1, [r])
    batch = run_and_learn(WaterWorldTorchEnv(R, seed=11), batch_agent, chunks=2, steps=25)
    alone = run_and_learn(WaterWorldTorchEnv(1, seed=11, world_ids=[r]), alone_agent, 2, 25)
    assert torch.equal(batch[keys.ACTION][r], alone[keys.ACTION][0])
    assert torch.equal(batch[keys.OBSERVATION][r], alone[keys.OBSERVATION][0])
    assert not torch.equal(batch[keys.ACTION][0], batch[keys.ACTION][r])  # runs do differ
    for name, layer in batch_agent.layers.items():
        assert torch.equal(layer.weights[r], alone_agent.layers[name].weights[0]), name
        assert layer.weights[r].abs().sum() > 0


# ---------------------------------------------------------------------------------------------
# Behaviour: greedy on desire-weighted OVFs, ties at random, exploration
# ---------------------------------------------------------------------------------------------


def one_ovf_agent(q, num_runs: int, epsilon: float = 0.0, seed: int = 0) -> NeoRLAgent:
    """PC on a 2 x 2 map; Q of tile 1 (top right) from tile 0 (top left) is set to ``q``."""
    agent = NeoRLAgent([PlaceCells(WORLD, resolutions=(2,))], num_runs, epsilon=epsilon,
                       seed=seed)
    # Block 0 holds [R, features, actions, OVFs]: feature 0 is the agent's tile, OVF 1 the creep's.
    agent.layers["pc"].block_weights(0)[:, 0, :, 1] = torch.tensor(q)
    return agent


def action_counts(agent: NeoRLAgent, state: TensorDict, calls: int) -> torch.Tensor:
    """How often each run took each action over repeated calls on one state, [R, A]."""
    counts = torch.zeros(state.batch_size[0], 4, dtype=torch.long)
    for _ in range(calls):
        action = agent(state.clone())[keys.ACTION]
        counts[torch.arange(len(action)), action] += 1
    return counts


def test_greedy_action_maximises_the_desire_weighted_value():
    q = [0.1, 0.7, 0.3, 0.2]
    agent = one_ovf_agent(q, num_runs=2)
    # Agent in tile 0 (top left), one creep in tile 1 (top right): green in run 0, red in run 1.
    state = hand_state([[60.0, 60.0]] * 2, [[[190.0, 60.0]]] * 2, [[KIND_GREEN], [KIND_RED]])
    out = agent(state.clone())
    torch.testing.assert_close(out[ACTION_VALUE], torch.tensor([q, [-v for v in q]]))
    # Green is worth +1: the best action; red is worth -1: the action least likely to reach it.
    assert out[keys.ACTION].tolist() == [S, N]
    counts = action_counts(agent, state, 20)
    assert counts[0, S] == 20 and counts[1, N] == 20


def test_tied_greedy_actions_are_broken_at_random():
    agent = one_ovf_agent([0.5, 0.5, 0.2, 0.5], num_runs=8)
    state = hand_state([[60.0, 60.0]] * 8, [[[190.0, 60.0]]] * 8, [[KIND_GREEN]] * 8)
    counts = action_counts(agent, state, 60).sum(dim=0)  # 480 choices
    assert counts[E] == 0
    share = counts[[N, S, W]] / counts.sum()
    assert ((share > 0.27) & (share < 0.40)).all(), share


def test_epsilon_one_gives_uniform_actions_whatever_the_values():
    agent = one_ovf_agent([0.1, 0.9, 0.3, 0.2], num_runs=16, epsilon=1.0)
    state = hand_state([[60.0, 60.0]] * 16, [[[190.0, 60.0]]] * 16, [[KIND_GREEN]] * 16)
    share = action_counts(agent, state, 100).sum(dim=0) / 1600
    assert ((share > 0.22) & (share < 0.28)).all(), share


def test_small_epsilon_explores_at_that_rate():
    agent = one_ovf_agent([0.1, 0.9, 0.3, 0.2], num_runs=16, epsilon=0.2)
    state = hand_state([[60.0, 60.0]] * 16, [[[190.0, 60.0]]] * 16, [[KIND_GREEN]] * 16)
    share = action_counts(agent, state, 100).sum(dim=0) / 1600
    # Greedy S with probability 0.8, and each action with 0.2 / 4 = 0.05 more.
    assert 0.82 < share[S] < 0.88, share
    assert ((share[[N, E, W]] > 0.03) & (share[[N, E, W]] < 0.07)).all(), share


def test_zero_desire_gives_uniform_random_actions_whatever_the_ovfs_learned():
    R = 32
    env = WaterWorldTorchEnv(R, seed=0)
    state = env.reset()
    agent = NeoRLAgent(pc_ovc(), R, epsilon=0.0, seed=1)
    generator = torch.Generator().manual_seed(0)
    for layer in agent.layers.values():  # OVFs with strong, distinct opinions
        layer.weights.copy_(torch.rand(layer.weights.shape, generator=generator))
    # With desire, the same state always gives the same greedy action.
    assert (action_counts(agent, state, 10).amax(dim=1) == 10).all()
    agent.set_desire((0.0, 0.0))
    assert (agent(state.clone())[ACTION_VALUE] == 0).all()
    counts = action_counts(agent, state, 80)  # 2560 choices
    share = counts.sum(dim=0) / counts.sum()
    assert ((share > 0.22) & (share < 0.28)).all(), share
    assert ((counts > 0).sum(dim=1) >= 3).all()  # every run wanders over the actions


# ---------------------------------------------------------------------------------------------
# Learning does not depend on reward or desire
# ---------------------------------------------------------------------------------------------


def test_ovfs_learn_the_same_whatever_the_game_rewards():
    base = WaterWorldConfig()
    other = base.replace(green_reward=5.0, red_reward=2.0)
    runs = []
    for config in (base, other):
        env = WaterWorldTorchEnv(4, config=config, seed=2)
        agent = NeoRLAgent(pc_ovc(), 4, epsilon=0.5, seed=2)
        runs.append((run_and_learn(env, agent, chunks=3, steps=50), weights_of(agent)))
    (trajectory, weights), (trajectory_other, weights_other) = runs
    # Creeps were caught, so the rewards differ, ...
    assert trajectory[keys.NEXT, keys.CAUGHT].any()
    assert not torch.equal(trajectory[keys.NEXT, keys.REWARD],
                           trajectory_other[keys.NEXT, keys.REWARD])
    # ... but neither behaviour nor what was learned does.
    assert torch.equal(trajectory[keys.ACTION], trajectory_other[keys.ACTION])
    assert_same_weights(weights, weights_other)


def test_nothing_is_learned_across_a_board_reset():
    env = WaterWorldTorchEnv(2, seed=0)
    agent = NeoRLAgent(pc_ovc(), num_runs=2, seed=0)
    env.reset()
    for slot, where in enumerate([(200.0, 40.0), (40.0, 200.0), (210.0, 210.0)]):
        env.engine.set_creep(0, slot, where, kind=KIND_RED)  # world 0: no green, the board resets
    step = env.rollout(1, agent, auto_reset=False, tensordict=env_state(env),
                       break_when_any_done=False)
    assert step[keys.NEXT, keys.BOARD_RESET].tolist() == [[True], [False]]
    agent.learn(step)
    for name, layer in agent.layers.items():
        assert (layer.weights[0] == 0).all(), name  # the jump to the centre was not learned
        assert (layer.weights[1] != 0).any(), name  # an ordinary step was


def test_agents_with_different_desires_learn_the_same_ovfs_from_the_same_batch():
    env = WaterWorldTorchEnv(3, seed=4)
    batch = env.rollout(60, random_policy(0), break_when_any_done=False)
    learned = []
    for desire in ((1.0, -1.0), (0.0, 1.0), (0.0, 0.0)):
        agent = NeoRLAgent(pc_ovc(), 3, desire=desire, seed=0)
        agent.learn(batch)
        learned.append(weights_of(agent))
    assert all(w.abs().sum() > 0 for w in learned[0].values())
    assert_same_weights(learned[0], learned[1])
    assert_same_weights(learned[0], learned[2])


# ---------------------------------------------------------------------------------------------
# Desire override: latent learning, behaviour changes at once
# ---------------------------------------------------------------------------------------------

STEP = 12.5  # lattice spacing (px): finer than the smallest PC tile (250 / 13 = 19 px)
SWEEPS = 8  # passes over the lattice, each in a fresh random order


def lattice_transitions(lo: float, hi: float, step: float):
    """Every point of a square lattice over [lo, hi]^2 with every action moving it one spacing."""
    axis = torch.arange(lo, hi + 1e-9, step, dtype=torch.float64)
    iy, ix = torch.meshgrid(axis, axis, indexing="ij")
    points = torch.stack([ix.reshape(-1), iy.reshape(-1)], dim=-1)
    x = points.repeat_interleave(4, dim=0)
    actions = torch.arange(4).repeat(len(points))
    directions = torch.tensor(ACTION_DIRECTIONS, dtype=torch.float64)
    return x, actions, (x + step * directions[actions]).clamp(lo, hi)


def train_on_lattice(agent: NeoRLAgent) -> None:
    """Teach the OVFs from transitions covering the whole arena, with the agent's own gamma.

    Why not a short run of the env: with momentum, an action moves the agent far less in one step
    than its velocity does, and position alone (what PC and OVC see) hides the velocity, so a few
    thousand random steps leave the OVFs too noisy for every run to choose the right first
    action. The lattice gives every OVF the same clean experience of moving north, south, east
    and west from everywhere; desire plays no part in it.
    """
    generator = torch.Generator().manual_seed(0)
    boxes = {"pc": (RADIUS, WORLD - RADIUS), "ovc": (-(WORLD - 2 * RADIUS), WORLD - 2 * RADIUS)}
    R = agent.num_runs
    for m in agent.modalities:
        x, actions, x_next = lattice_transitions(*boxes[m.name], STEP)
        order = torch.cat([torch.randperm(len(x), generator=generator) for _ in range(SWEEPS)])
        T = len(order)
        phi = m.navigation_map.indices(x[order])[None, :, None].expand(R, T, 1, -1)
        next_phi = m.navigation_map.indices(x_next[order])[None, :, None].expand(R, T, 1, -1)
        agent.layers[m.name].td_update(
            phi, actions[order][None].expand(R, T), next_phi,
            torch.ones(R, T, 1, dtype=torch.bool), alpha=0.5, gamma=agent.gamma,
        )


@pytest.fixture(scope="module", params=["paper", "recommended", "recommended-counts"])
def lattice_agent(request) -> NeoRLAgent:
    """Two runs of a PC + OVC agent (2 creeps) whose OVFs learned the arena from the lattice.

    The paper's agent, the recommended one's first two options (N5-N13, aversion balance) and
    those with its learning and exploration options (count steps, gamma 0.95, exploration bonus
    0.1; configs/neorl-recommended.yaml also has velocity tiles, which the lattice's position-only
    transitions cannot teach): the desire switch must act at once in each.
    """
    if request.param == "paper":
        agent = NeoRLAgent(pc_ovc(num_creeps=2), num_runs=2, epsilon=0.0, seed=0)
    else:
        fine = (5, 7, 11, 13)
        modalities = [PlaceCells(WORLD, resolutions=fine),
                      ObjectVectorCells(WORLD, 2, resolutions=fine)]
        counts = {"step_size": "count", "gamma": 0.95, "exploration_bonus": 0.1} \
            if request.param == "recommended-counts" else {}
        agent = NeoRLAgent(modalities, num_runs=2, epsilon=0.0, seed=0, aversion_balance=True,
                           **counts)
    train_on_lattice(agent)
    return agent


def first_catches(rollout: TensorDict) -> list[int]:
    """Kind of the first creep each run caught (-1 if none)."""
    caught = rollout[keys.NEXT, keys.CAUGHT]  # [R, T, C]
    kinds = rollout[keys.NEXT, keys.CONTACT_KIND]
    out = []
    for r in range(caught.shape[0]):
        steps = caught[r].any(dim=-1).nonzero()
        out.append(int(kinds[r, steps[0, 0]][caught[r, steps[0, 0]]][0]) if len(steps) else -1)
    return out


@pytest.mark.skipif(not numba_available(), reason="the lattice training needs the numba kernels")
@pytest.mark.parametrize(
    ("red", "green", "to_red", "to_green"),
    [
        ((40.0, 125.0), (210.0, 125.0), W, E),
        ((210.0, 125.0), (40.0, 125.0), E, W),
        ((125.0, 40.0), (125.0, 210.0), N, S),
        ((125.0, 210.0), (125.0, 40.0), S, N),
    ],
    ids=["red-west", "red-east", "red-north", "red-south"],
)
def test_desire_override_sends_the_agent_to_red_at_once_without_relearning(
    lattice_agent, red, green, to_red, to_green
):
    agent = copy.deepcopy(lattice_agent)
    agent.learning = False
    learned = weights_of(agent)
    env = WaterWorldTorchEnv(2, seed=0, num_creeps=2)  # default physics, momentum included

    def play(desire):
        agent.set_desire(desire)
        env.reset()
        for b in range(2):
            env.engine.set_agent(b, (125.0, 125.0))
            env.engine.set_creep(b, 0, red, kind=KIND_RED)
            env.engine.set_creep(b, 1, green, kind=KIND_GREEN)
        rollout = env.rollout(25, agent, auto_reset=False, tensordict=env_state(env),
                              break_when_any_done=False)
        return rollout[keys.ACTION][:, 0].tolist(), first_catches(rollout), rollout

    # Green desirable, red to avoid: both runs head for green and catch it first.
    assert play((1.0, -1.0))[:2] == ([to_green] * 2, [KIND_GREEN] * 2)
    # Red desirable, green indifferent: at once, with the same OVFs, both head for red.
    actions, caught, rollout = play((0.0, 1.0))
    assert (actions, caught) == ([to_red] * 2, [KIND_RED] * 2)
    # Desire per run: run 0 wants green, run 1 red.
    assert play(torch.tensor([[1.0, 0.0], [0.0, 1.0]]))[:2] == ([to_green, to_red],
                                                                [KIND_GREEN, KIND_RED])
    # Neither set_desire nor learn() with learning off touched the OVFs ...
    stats = agent.learn(rollout)
    assert stats.transitions == 0 and all((e == 0).all() for e in stats.abs_td_error.values())
    assert_same_weights(weights_of(agent), learned)
    # ... while learning on would have.
    learner = copy.deepcopy(agent)
    learner.learning = True
    learner.learn(rollout)
    assert any(not torch.equal(learner.layers[n].weights, learned[n]) for n in learned)


# ---------------------------------------------------------------------------------------------
# Errors
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"alpha": 0.0}, "alpha must be a number in (0, 1], got alpha=0.0"),
        ({"alpha": 1.5}, "alpha must be a number in (0, 1], got alpha=1.5"),
        ({"alpha": True}, "alpha must be a number in (0, 1], got alpha=True"),
        ({"gamma": 1.0}, "gamma must be a number in [0, 1), got gamma=1.0"),
        ({"gamma": -0.1}, "gamma must be a number in [0, 1), got gamma=-0.1"),
        ({"gamma": float("nan")}, "gamma must be a number in [0, 1), got gamma=nan"),
        ({"epsilon": -0.01}, "epsilon must be a number in [0, 1], got epsilon=-0.01"),
        ({"epsilon": 1.01}, "epsilon must be a number in [0, 1], got epsilon=1.01"),
        ({"desire": (1.0, 2.0, 3.0)},
         "desire must be finite, [2] (green, red) or [R=2, 2], got [1.0, 2.0, 3.0]"),
        ({"desire": [[1.0, 0.0]] * 3},
         "desire must be finite, [2] (green, red) or [R=2, 2], got [[1.0, 0.0], [1.0, 0.0], "),
        ({"desire": (float("nan"), 1.0)}, "desire must be finite"),
        ({"run_ids": [0, 1, 2]}, "run_ids must have 2 entries, got 3"),
        ({"coupling": "dense"}, "coupling must be one of ('per-map', 'all-maps')"),
    ],
)
def test_bad_parameters_raise_naming_them(kwargs, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        NeoRLAgent(pc_ovc(), num_runs=2, **kwargs)


def test_bad_desire_override_raises_and_keeps_the_old_desire():
    agent = NeoRLAgent(pc_ovc(), num_runs=2, desire=(1.0, -1.0))
    with pytest.raises(ValueError, match=re.escape("got [1.0, 2.0, 3.0]")):
        agent.set_desire((1.0, 2.0, 3.0))
    torch.testing.assert_close(agent.desire_by_kind, torch.tensor([[1.0, -1.0]] * 2))


def test_modalities_must_be_given_and_distinct():
    with pytest.raises(ValueError, match=re.escape("modalities must name at least one modality")):
        NeoRLAgent([], num_runs=1)
    with pytest.raises(ValueError, match=re.escape("modality names must be distinct")):
        NeoRLAgent([PlaceCells(), PlaceCells()], num_runs=1)


def test_learn_needs_a_run_by_time_batch():
    env = WaterWorldTorchEnv(2, seed=0)
    agent = NeoRLAgent(pc_ovc(), num_runs=2)
    td = env.rand_step(env.reset())
    message = "learn needs a batch [R=2, T], got batch_size (2,)"
    with pytest.raises(ValueError, match=re.escape(message)):
        agent.learn(td)


# ---------------------------------------------------------------------------------------------
# Options of the desire-weighted sum: resolution weights, aversion near the element only
# ---------------------------------------------------------------------------------------------


def random_ovfs(agent: NeoRLAgent, seed: int = 0) -> None:
    generator = torch.Generator().manual_seed(seed)
    for layer in agent.layers.values():
        layer.weights.copy_(torch.rand(layer.weights.shape, generator=generator))


STATE_3 = ([[60.0, 200.0]], [[[190.0, 60.0], [70.0, 180.0], [127.0, 131.0]]],
           [[KIND_GREEN, KIND_RED, KIND_RED]])


@pytest.mark.parametrize("backend", BACKENDS)
def test_resolution_weights_weigh_each_resolutions_part_of_the_action_value(backend):
    resolutions = (2, 3, 5, 7, 11, 13)
    weights = [0.0, 0.5, 1.0, 2.0, 1.0, 3.0]

    def values(w):
        agent = NeoRLAgent(pc_ovc(), 1, backend=backend, resolution_weights=w)
        random_ovfs(agent)
        return agent.action_values(hand_state(*STATE_3))

    default = values(None)
    torch.testing.assert_close(values([1.0] * 6), default)
    parts = [values([1.0 if j == i else 0.0 for j in range(6)]) for i in range(len(resolutions))]
    torch.testing.assert_close(sum(parts), default, rtol=1e-5, atol=1e-5)
    assert all(p.abs().sum() > 0 for p in parts)
    weighted = sum(w * p for w, p in zip(weights, parts, strict=True))
    torch.testing.assert_close(values(weights), weighted, rtol=1e-5, atol=1e-5)
    assert not torch.allclose(values(weights), default)


def test_resolution_weights_need_one_weight_per_resolution():
    with pytest.raises(ValueError, match=re.escape("resolution_weights has 2 entries but")):
        NeoRLAgent(pc_ovc(), 1, resolution_weights=[1.0, 1.0])
    with pytest.raises(ValueError, match=re.escape("resolution_weights must be numbers >= 0")):
        NeoRLAgent(pc_ovc(), 1, resolution_weights=[1.0] * 5 + [-1.0])
    with pytest.raises(ValueError, match=re.escape("aversion_radius must be a number > 0")):
        NeoRLAgent(pc_ovc(), 1, aversion_radius=0.0)


@pytest.mark.parametrize("modality", ["pc", "ovc"])
def test_aversion_radius_drops_far_aversive_creeps_and_keeps_the_rest(modality):
    # Agent at (60, 200): the green (190, 60) is 191 px away, red 1 (70, 180) 22 px, red 2
    # (127, 131) 96 px. With a radius of 50 px only red 2 stops counting.
    m = pc_ovc()[0 if modality == "pc" else 1]
    state = hand_state(*STATE_3)
    plain = NeoRLAgent([m], 1)
    near = NeoRLAgent([m], 1, aversion_radius=50.0)
    tiles, desire = plain.desire(m, state)
    near_tiles, near_desire = near.desire(m, state)
    assert torch.equal(tiles, near_tiles)
    if modality == "pc":
        # PC's one stream holds the creeps' tiles one creep after the other (M tiles each).
        M = m.navigation_map.num_resolutions
        expected = desire.clone()
        expected[..., 2 * M : 3 * M] = 0.0
    else:
        # OVC: one stream per creep; stream 2 (red 2) desires nothing.
        expected = desire.clone()
        expected[:, 2] = 0.0
    torch.testing.assert_close(near_desire, expected)
    assert (near_desire < 0).any() and (near_desire > 0).any()
    # Flipped desire: the green (191 px away) is now the aversive one and drops out; the reds
    # are desirable and count wherever they are.
    plain.set_desire((-1.0, 1.0))
    near.set_desire((-1.0, 1.0))
    flipped = near.desire(m, state)[1]
    assert (flipped < 0).sum() == 0
    torch.testing.assert_close(flipped.clamp_min(0), plain.desire(m, state)[1].clamp_min(0))


def test_aversion_radius_keeps_an_aversive_creep_at_exactly_the_radius():
    m = PlaceCells(WORLD)
    state = hand_state([[100.0, 100.0]], [[[130.0, 140.0]]], [[KIND_RED]])  # 50 px away
    assert (NeoRLAgent([m], 1, aversion_radius=50.0).desire(m, state)[1] < 0).all()
    assert (NeoRLAgent([m], 1, aversion_radius=49.9).desire(m, state)[1] == 0).all()


def learn_backwards(agent: NeoRLAgent, batch: TensorDict) -> None:
    """Learn a batch once more, backwards in time, by hand."""
    for m in agent.modalities:
        phi = m.features(batch)
        next_phi, valid = m.next_features(batch, batch.get(keys.NEXT))
        agent.layers[m.name].td_update(
            phi.flip(1), batch.get(keys.ACTION).flip(1), next_phi.flip(1), valid.flip(1),
            agent.alpha, agent.gamma,
        )


def test_replay_learns_the_last_batches_again_newest_first_each_backwards():
    env = WaterWorldTorchEnv(2, seed=4)
    rollout = env.rollout(40, random_policy(0), break_when_any_done=False)
    first, second = rollout[:, :20], rollout[:, 20:]
    replaying = NeoRLAgent(pc_ovc(), 2, replay_batches=2)
    by_hand = NeoRLAgent(pc_ovc(), 2)
    replaying.learn(first)
    by_hand.learn(first)
    learn_backwards(by_hand, first)
    assert_same_weights(weights_of(replaying), weights_of(by_hand))
    # A copy through the state dict keeps the history, so it replays exactly the same.
    restored = NeoRLAgent(pc_ovc(), 2, replay_batches=2)
    restored.load_state_dict(replaying.state_dict())
    for agent in (replaying, restored):
        agent.learn(second)
    by_hand.learn(second)
    learn_backwards(by_hand, second)
    learn_backwards(by_hand, first)
    assert_same_weights(weights_of(replaying), weights_of(by_hand))
    assert_same_weights(weights_of(restored), weights_of(by_hand))
    plain = NeoRLAgent(pc_ovc(), 2)
    plain.learn(first)
    plain.learn(second)
    assert any(not torch.equal(plain.layers[n].weights, replaying.layers[n].weights)
               for n in ("pc", "ovc"))
    with pytest.raises(ValueError, match=re.escape("replay_batches must be an integer >= 0")):
        NeoRLAgent(pc_ovc(), 2, replay_batches=-1)


@pytest.mark.parametrize("modality", ["pc", "ovc"])
def test_aversion_balance_scales_aversion_down_to_the_attraction(modality):
    m = pc_ovc()[0 if modality == "pc" else 1]

    def creep_values(kinds, desire, balance):
        agent = NeoRLAgent([m], 1, desire=desire, aversion_balance=balance)
        state = hand_state(STATE_3[0], STATE_3[1], [kinds])
        desire = agent.desire(m, state)[1]
        if modality == "pc":  # one stream, M tiles per creep, share 1 (no grid lines here)
            return desire.view(3, -1)[:, 0].tolist()
        return (desire.sum(-1) / m._origin_shares.sum()).view(-1).tolist()

    G, R = KIND_GREEN, KIND_RED
    # Two reds and a green: the reds weigh -0.5 each, together as much as the green.
    assert creep_values([G, R, R], (1.0, -1.0), True) == pytest.approx([1.0, -0.5, -0.5])
    assert creep_values([G, R, R], (1.0, -1.0), False) == pytest.approx([1.0, -1.0, -1.0])
    # One red and two greens: aversion is below attraction already and stays.
    assert creep_values([G, G, R], (1.0, -1.0), True) == pytest.approx([1.0, 1.0, -1.0])
    # Flipped at once: two greens aversive, one red desired.
    assert creep_values([G, R, G], (-1.0, 1.0), True) == pytest.approx([-0.5, 1.0, -0.5])
    # Nothing desirable: aversion keeps its full weight (the agent still flees).
    assert creep_values([R, R, R], (1.0, -1.0), True) == pytest.approx([-1.0, -1.0, -1.0])


def test_a_state_dict_from_before_replay_still_loads():
    agent = NeoRLAgent(pc_ovc(), 2)
    old = {k: v for k, v in agent.state_dict().items() if k != "_extra_state"}
    NeoRLAgent(pc_ovc(), 2).load_state_dict(old)  # no "Missing key(s)" error


# ---------------------------------------------------------------------------------------------
# Option: a count-based exploration bonus
# ---------------------------------------------------------------------------------------------


def bonus_agent(q, num_runs: int, bonus: float) -> NeoRLAgent:
    """one_ovf_agent's 2 x 2 PC agent with count steps and an exploration bonus."""
    agent = NeoRLAgent([PlaceCells(WORLD, resolutions=(2,))], num_runs, epsilon=0.0,
                       step_size="count", exploration_bonus=bonus)
    agent.layers["pc"].block_weights(0)[:, 0, :, 1] = torch.tensor(q)
    return agent


def test_exploration_bonus_prefers_the_untried_action_over_a_slightly_better_tried_one():
    # S is worth 0.02 more than the others but was tried 99 times in tile 0: novelty 0.1
    # against 1 for the untried N, E and W, so a bonus of 0.1 picks one of them (0.1 > 0.02 + 0.01).
    state = hand_state([[60.0, 60.0]] * 8, [[[190.0, 60.0]]] * 8, [[KIND_GREEN]] * 8)
    q = [0.50, 0.52, 0.50, 0.50]
    plain, bonus = bonus_agent(q, 8, 0.0), bonus_agent(q, 8, 0.1)
    for agent in (plain, bonus):
        agent.layers["pc"].update_counts[:, 0 * 4 + S] = 99.0  # feature 0, action S
    assert (action_counts(plain, state, 10)[:, S] == 10).all()
    counts = action_counts(bonus, state, 10)
    assert (counts[:, S] == 0).all() and counts[:, [N, E, W]].sum() == 80
    # The logged action values stay the desire-weighted OVFs, without the bonus.
    torch.testing.assert_close(bonus(state.clone())[ACTION_VALUE], torch.tensor([q] * 8))


def test_exploration_bonus_fades_as_an_action_is_learned_from():
    state = hand_state([[60.0, 60.0]] * 2, [[[190.0, 60.0]]] * 2, [[KIND_GREEN]] * 2)
    agent = bonus_agent([0.0] * 4, 2, 0.1)
    features = {"pc": agent.modalities[0].features(state)}
    torch.testing.assert_close(agent._novelty(features), torch.ones(2, 4))
    # Three TD updates of action E from tile 0 (a step that stays in tile 0).
    phi = features["pc"].unsqueeze(1).expand(2, 3, 1, 1)
    agent.layers["pc"].td_update(phi, torch.full((2, 3), E), phi, torch.ones(2, 3, 1, dtype=bool),
                                 0.05, 0.99)
    novelty = agent._novelty(features)
    torch.testing.assert_close(novelty[:, E], torch.full((2,), 0.5))  # 1 / sqrt(1 + 3)
    torch.testing.assert_close(novelty[:, [N, S, W]], torch.ones(2, 3))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"exploration_bonus": -0.1, "step_size": "count"},
         "exploration_bonus must be a number >= 0, got exploration_bonus=-0.1"),
        ({"exploration_bonus": True, "step_size": "count"},
         "exploration_bonus must be a number >= 0, got exploration_bonus=True"),
        ({"exploration_bonus": 0.1},
         "exploration_bonus=0.1 reads the update counts that step_size='count' keeps; got "
         "step_size='constant'"),
    ],
)
def test_bad_exploration_bonus_raises_naming_it(kwargs, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        NeoRLAgent(pc_ovc(), num_runs=2, **kwargs)
