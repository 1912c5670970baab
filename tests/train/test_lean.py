"""The trainer's lean loop gives the Collector loop's results to the bit."""

import numpy as np
import pytest
import torch

from neorl_torch.agent.config import AgentConfig, build_agent
from neorl_torch.envs import KIND_GREEN, KIND_RED
from neorl_torch.envs.torchrl_env import WaterWorldTorchEnv
from neorl_torch.nres.tile_map import MultiResolutionMap
from neorl_torch.train.config import TrainConfig
from neorl_torch.train.lean import LeanLoop, lean_supported
from neorl_torch.train.trainer import NeoRLTrainer


def _config(agent, runs=3, minutes=0.1, **changes):
    return TrainConfig(name="lean", runs=runs, minutes=minutes, seed=4, agent=agent,
                       value_map_every_minutes=0.0, checkpoint_every_seconds=1e9, **changes)


def _train(config, lean, env=None, agent=None, on_phase=None):
    trainer = NeoRLTrainer(config, None, tensorboard=False, progress=False, lean=lean, env=env,
                           agent=agent, on_phase=on_phase)
    return trainer, trainer.train()


def _assert_same(a, b):
    (ta, ra), (tb, rb) = a, b
    assert ra.rewards.tobytes() == rb.rewards.tobytes()
    assert np.array_equal(ra.green, rb.green) and np.array_equal(ra.red, rb.red)
    for name, layer in ta.agent.layers.items():
        assert torch.equal(layer.weights, tb.agent.layers[name].weights), name
    assert int(ta.agent._steps_taken) == int(tb.agent._steps_taken)
    wa, wb = ta.env.world_state(), tb.env.world_state()
    assert wa["bodies"].tobytes() == wb["bodies"].tobytes() and wa["rng"] == wb["rng"]


@pytest.mark.parametrize(
    "agent",
    [
        AgentConfig(modalities=["pc", "ovc"]),
        AgentConfig(modalities=["ovc", "pc"], coupling="all-maps", resolutions=[2, 3, 4]),
        AgentConfig(modalities=["pc"], epsilon=0.3, desire=[1.0, 0.5]),
        AgentConfig(modalities=["ovc"], resolutions=[3, 6]),
        AgentConfig(modalities=["pc", "ovc"], resolution_weights=[0, 0.5, 1, 1, 2, 1],
                    aversion_radius=60.0, replay_batches=2),
        AgentConfig(modalities=["ovc"], resolutions=[3, 6], aversion_radius=40.0,
                    desire=[-1.0, 1.0], epsilon=0.2),
        AgentConfig(modalities=["pc", "ovc"], aversion_balance=True, desire=[0.7, -0.9],
                    aversion_radius=150.0),
    ],
    ids=["pc+ovc", "ovc+pc-all-maps", "pc-explore", "ovc", "pc+ovc-options", "ovc-aversion",
         "balance"],
)
def test_lean_loop_equals_collector_loop(agent):
    config = _config(agent, batch_seconds=0.1)
    lean = _train(config, True)
    assert isinstance(lean[0], NeoRLTrainer) and lean[1].rewards.shape == (3, 30)
    _assert_same(lean, _train(config, False))
    assert any(layer.weights.abs().sum() > 0 for layer in lean[0].agent.layers.values())


def test_lean_loop_follows_desire_changes_between_batches():
    def on_phase(trainer, step):
        trainer.agent.set_desire([0.0, 0.0] if step < 100 else [1.0, -1.0])

    config = _config(AgentConfig(modalities=["pc", "ovc"]))
    _assert_same(_train(config, True, on_phase=on_phase), _train(config, False, on_phase=on_phase))


@pytest.mark.parametrize("options", [False, True], ids=["paper", "options"])
def test_lean_loop_equals_collector_loop_with_creeps_on_grid_lines(options):
    # A creep exactly on an interior grid line switches every run's PC desire to corner tiles
    # (docs/design.md, "Behaviour from desire"): the lean kernel must make the same switch. Weights
    # are random so that the desire-weighted values, not ties, choose the actions.
    results = []
    for lean in (True, False):
        config = _config(AgentConfig(modalities=["pc", "ovc"]), runs=4, minutes=0.02)
        env = WaterWorldTorchEnv(4, config.world_config(), seed=config.seed)
        env.engine.reset()
        env.engine.set_creep(1, 0, (125.0, 100.0), kind=KIND_GREEN)  # x on the middle line
        env.engine.set_creep(2, 1, (62.5, 187.5), kind=KIND_RED)  # a corner at even N
        env.load_world_state(env.world_state())
        agent = build_agent(config.agent, list(range(4)), config.seed, config.world_config())
        if options:
            agent.resolution_weights = torch.tensor([0.5, 0.0, 1.0, 2.0, 1.0, 1.0])
            agent.aversion_radius = 80.0
            agent.aversion_balance = True
        generator = torch.Generator().manual_seed(0)
        for layer in agent.layers.values():
            layer.weights.copy_(torch.rand(layer.weights.shape, generator=generator))
        results.append(_train(config, lean, env=env, agent=agent))
    _assert_same(*results)


def test_lean_loop_is_used_only_where_it_applies():
    config = _config(AgentConfig(modalities=["pc", "ovc"]))
    trainer = NeoRLTrainer(config, None, tensorboard=False, progress=False)
    assert lean_supported(trainer.env, trainer.agent)
    speed = _config(AgentConfig(modalities=["pc"], resolutions=[2, 3], velocity_resolutions=[2, 3]))
    trainer = NeoRLTrainer(speed, None, tensorboard=False, progress=False)
    assert lean_supported(trainer.env, trainer.agent)  # velocity maps: the kernels know them
    bonus = _config(AgentConfig(modalities=["pc"], step_size="count", exploration_bonus=0.1,
                                velocity_tiles=5))
    trainer = NeoRLTrainer(bonus, None, tensorboard=False, progress=False)
    assert lean_supported(trainer.env, trainer.agent)
    trainer.agent.modalities[0].extra_maps = (MultiResolutionMap((2, 3), 0.0, 1.0), object())
    assert not lean_supported(trainer.env, trainer.agent)  # a map the kernels do not know
    torch_backend = _config(AgentConfig(modalities=["pc"], backend="torch"))
    trainer = NeoRLTrainer(torch_backend, None, tensorboard=False, progress=False)
    assert not lean_supported(trainer.env, trainer.agent)
    with pytest.raises(ValueError, match="LeanLoop needs"):
        LeanLoop(trainer.env, trainer.agent, 10)


def test_lean_loop_options_change_what_the_agent_does():
    # The option rows above would pass trivially if the lean kernel ignored the options.
    plain = _train(_config(AgentConfig(modalities=["pc", "ovc"]), minutes=0.2), True)[0]
    for options in ({"resolution_weights": [0, 0, 1, 1, 1, 1]}, {"aversion_radius": 30.0},
                    {"replay_batches": 1}, {"aversion_balance": True}):
        changed = _train(_config(AgentConfig(modalities=["pc", "ovc"], **options),
                                 minutes=0.2), True)[0]
        assert not torch.equal(changed.agent.layers["pc"].weights,
                               plain.agent.layers["pc"].weights), options


_NEW_AGENT = {"resolutions": [5, 7, 11, 13], "aversion_balance": True, "step_size": "count",
              "gamma": 0.95, "exploration_bonus": 0.1, "velocity_tiles": 5}


@pytest.mark.parametrize(
    "agent",
    [
        AgentConfig(modalities=["pc", "ovc"], **_NEW_AGENT),
        AgentConfig(modalities=["ovc", "pc"], **{**_NEW_AGENT, "velocity_tiles": 3,
                                                 "velocity_resolutions": [2, 3, 4, 5]}),
        AgentConfig(modalities=["pc"], **{**_NEW_AGENT, "exploration_bonus": 0.5}),
        AgentConfig(modalities=["ovc"], resolutions=[3, 6], velocity_resolutions=[2, 3],
                    step_size="count"),
        AgentConfig(modalities=["pc", "ovc"], coupling="all-maps", resolutions=[2, 3],
                    velocity_tiles=4, step_size="count", exploration_bonus=0.2),
    ],
    ids=["new-agent", "ovc+pc-both-velocity-maps", "pc-bonus", "ovc-velocity-map",
         "all-maps-bonus"],
)
def test_lean_loop_equals_collector_loop_with_velocity_maps_and_bonus(agent):
    # The recommended agent's options (issue 10): count-based step sizes, an exploration bonus
    # from the update counts, and velocity maps as extra feature maps of PC and OVC. Random
    # weights make the desire-weighted values, not ties, choose; 300 steps let the counts grow.
    results = []
    for lean in (True, False):
        config = _config(agent, runs=3, minutes=0.2, batch_seconds=0.4)
        agents = build_agent(config.agent, list(range(3)), config.seed, config.world_config())
        generator = torch.Generator().manual_seed(1)
        for layer in agents.layers.values():
            layer.weights.copy_(torch.rand(layer.weights.shape, generator=generator) * 0.1)
        results.append(_train(config, lean, agent=agents))
    assert lean_supported(results[0][0].env, results[0][0].agent)
    _assert_same(*results)
    for name, layer in results[0][0].agent.layers.items():
        counts = layer.update_counts if layer.step_size == "count" else None
        if counts is not None:
            assert torch.equal(counts, results[1][0].agent.layers[name].update_counts), name
            assert counts.sum() > 0
        if layer.num_slots > layer.target_map.num_resolutions:  # the velocity blocks learned
            extra = layer.blocks[layer.target_map.num_resolutions]
            assert layer.weights[:, extra.offset:].abs().sum() > 0, name


def test_lean_loop_bonus_and_velocity_maps_change_what_the_agent_does():
    # The rows above would pass trivially if the lean kernels ignored bonus or velocity maps.
    base = {"modalities": ["pc", "ovc"], "resolutions": [3, 5], "step_size": "count"}

    def navigation_weights(options):
        agent = _train(_config(AgentConfig(**base, **options), minutes=0.2), True)[0].agent
        layer = agent.layers["pc"]
        end = layer.blocks[1].offset + layer.blocks[1].size * layer.num_actions * \
            layer.blocks[1].width
        return layer.weights[:, :end]

    plain = navigation_weights({})
    for options in ({"exploration_bonus": 0.3}, {"velocity_tiles": 3},
                    {"velocity_resolutions": [2, 3]}):
        assert not torch.equal(navigation_weights(options), plain), options


def test_lean_novelty_sums_in_torchs_order():
    # The kernel's novelty must be the agent's to the bit; rounding differences seldom change an
    # action in a short run, so the sum is checked directly (24 and 36 terms cross the 16-term
    # step of torch's cascade sum).
    from neorl_torch.train import _lean_kernels as kernels

    config = _config(AgentConfig(modalities=["pc", "ovc"], **{**_NEW_AGENT,
                                                            "velocity_resolutions": [2, 3, 4, 5]}))
    agent = build_agent(config.agent, list(range(5)), config.seed, config.world_config())
    generator = torch.Generator().manual_seed(2)
    features = {}
    for m in agent.modalities:
        layer = agent.layers[m.name]
        layer.update_counts.copy_(torch.randint(0, 300, layer.update_counts.shape,
                                                generator=generator).float())
        low, high = layer._feature_low, layer._feature_high
        unit = torch.rand(5, m.num_streams, layer.num_slots, generator=generator,
                          dtype=torch.float64)
        features[m.name] = (low + (unit * (high - low)).long()).clamp_max(high - 1)
    expected = agent._novelty(features)
    A = agent.num_actions
    for r in range(5):
        for a in range(A):
            total = np.float32(0.0)
            for name, phi in features.items():
                counts = agent.layers[name].update_counts[r].numpy()
                size = np.float32(phi.shape[1] * phi.shape[2])
                total += kernels._novelty_sum(counts, phi[r].numpy(), a, A) / size
            assert np.float32(total / np.float32(2)).tobytes() == expected[r, a].numpy().tobytes()
