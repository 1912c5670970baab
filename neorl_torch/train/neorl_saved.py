"""Saving and loading neoRL agents (WaterWorld and the water maze, PC or latent).

What a neoRL run knows is its OVF weights, its desire, its random stream and, on the water maze,
its anticipated reward per tile; a latent agent also needs its encoder and the tile bounds its
calibration fixed. A sparse OVF layer saves the rows the run stored: ``layers.<m>.weights``
[used] (the zero row, then the rows written) and ``layers.<m>.rows`` [F]; a dense one (and every
file written before sparse storage) ``layers.<m>.weights`` [P]. Either loads into either.
:func:`neorl_payloads` takes them from the live agents of a chunk, one payload per run;
:class:`SavedNeoRL` builds the same agents from the saved config and loads them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase

from neorl_torch import keys
from neorl_torch.agent.policy import NeoRLAgent
from neorl_torch.train.agent_file import AgentFileError, make_payload, stack_runs
from neorl_torch.train.saved_agent import SavedAgent, world_config

#: State entries the runs of a batch share (all others are per run, dim 0).
SHARED = ("_steps_taken",)
#: State entries not saved: the replay history (``replay_batches``) of the whole batch; a loaded
#: agent starts with an empty one.
NOT_SAVED = ("_extra_state",)


def saved_config(arm: str, task: str, params: dict[str, Any], world: Any, seed: int,
                 minutes: float, agent: NeoRLAgent) -> dict[str, Any]:
    """The JSON-able config of a neoRL arm's saved agents (an encoder's shape if latent)."""
    config = {"kind": "neorl", "arm": arm, "task": task, "params": params,
              "world": dataclasses.asdict(world), "seed": int(seed), "minutes": float(minutes)}
    encoder = _latent_encoder(agent)
    if encoder is not None:
        config["encoder"] = {"image_size": encoder.image_size, "latent_dim": encoder.latent_dim,
                             "channels": list(encoder.channels)}
    return config


def neorl_payloads(agent: NeoRLAgent, config: dict[str, Any], run_ids: Sequence[int],
                   steps: int) -> list[dict[str, Any]]:
    """One saved-agent payload per run of the batched agents."""
    full = agent.state_dict()
    shared = {k: full[k] for k in SHARED}
    encoder = _latent_encoder(agent)
    if encoder is not None:
        shared.update({f"encoder.{k}": v for k, v in encoder.state_dict().items()})
        for m in agent.modalities:
            shared[f"bounds.{m.name}"] = torch.stack(
                [m.navigation_map.lo, m.navigation_map.hi]).to(torch.float64)
    per_run = {k: v for k, v in full.items() if k not in SHARED and k not in NOT_SAVED}
    used = {f"layers.{name}.weights": layer.used.cpu()
            for name, layer in agent.layers.items() if layer.storage == "sparse"}

    def own(key: str, value: torch.Tensor, r: int) -> torch.Tensor:
        # a sparse pool is saved up to what the run uses, not the batch's capacity
        return value[r, : int(used[key][r])] if key in used else value[r]

    return [
        make_payload(config, run, steps, {k: own(k, v, r) for k, v in per_run.items()}, shared)
        for r, run in enumerate(run_ids)
    ]


def _latent_encoder(agent: NeoRLAgent) -> Any:
    from neorl_torch.nres.latent import LatentModality

    latent = [m for m in agent.modalities if isinstance(m, LatentModality)]
    return latent[0].encoder if latent else None


def build_neorl(config: dict[str, Any], run_ids: Sequence[int],
                shared: dict[str, torch.Tensor] | None = None, device: str = "cpu"
                ) -> NeoRLAgent:
    """The agents a saved neoRL config describes, untrained (an encoder from ``shared``).

    They compute on ``device``, whatever device they learned on.
    """
    from neorl_torch.agent.config import AgentConfig, build_agent, self_motion
    from neorl_torch.config import from_dict

    params, task = config["params"], config["task"]
    agent_config = from_dict(AgentConfig, params.get("agent") or {}, "params.agent")
    agent_config.validate("params.agent")
    agent_config = dataclasses.replace(agent_config, device=str(device))
    if agent_config.device != "cpu" and agent_config.backend == "numba":
        agent_config = dataclasses.replace(agent_config, backend="torch")
    world = world_config(task, config["world"])
    if task == "waterworld":
        return build_agent(agent_config, list(run_ids), config["seed"], world=world)
    modalities = _saved_modalities(config, params, agent_config, shared or {})
    if modalities is None:
        from neorl_torch.nres.modalities import PlaceCells

        modalities = [
            PlaceCells(world.world_size, agent_config.resolutions, desire_source="anticipated",
                       **self_motion(agent_config))
        ]
    return build_agent(agent_config, list(run_ids), config["seed"], modalities=modalities)


def _saved_modalities(config: dict[str, Any], params: dict[str, Any], agent_config: Any,
                      shared: dict[str, torch.Tensor]) -> list[Any] | None:
    """Latent modalities from the saved encoder and tile bounds (None for PC)."""
    if params.get("modality", "pc") != "latent":
        return None
    from neorl_torch.agent.config import self_motion
    from neorl_torch.envs.maze_encoder import PixelEncoder
    from neorl_torch.envs.watermaze import PIXELS
    from neorl_torch.nres.latent import latent_modalities

    shape = config.get("encoder")
    if shape is None:
        raise AgentFileError("a latent neoRL agent file needs the encoder's shape in its config")
    encoder = PixelEncoder(shape["image_size"], shape["latent_dim"], tuple(shape["channels"]))
    weights = {k[len("encoder."):]: v for k, v in shared.items() if k.startswith("encoder.")}
    encoder.load_state_dict(weights)
    modalities = latent_modalities(
        encoder.eval(), params.get("pairs", [[0, 1]]), observation_key=PIXELS,
        resolutions=agent_config.resolutions, desire_source="anticipated",
        **self_motion(agent_config),
    )
    for m in modalities:
        m.set_bounds(*shared[f"bounds.{m.name}"].tolist())
    return modalities


class SavedNeoRL(SavedAgent):
    """Saved neoRL runs: desire-weighted OVFs; they keep learning unless ``learning`` is False.

    :meth:`set_desire` re-values every OVF at once, without relearning (the paper's point).
    """

    def stack(self, payloads: list[dict[str, Any]]) -> tuple[dict[str, torch.Tensor],
                                                            dict[str, torch.Tensor]]:
        """The runs' states stacked; sparse OVF pools (one length a run) padded with zeros."""
        first = payloads[0]["state"]
        pools = [k[: -len("rows")] + "weights" for k in first if k.endswith(".rows")]
        longest = {k: max(p["state"][k].numel() for p in payloads if k in p["state"])
                   for k in pools if all(k in p["state"] for p in payloads)}
        padded = []
        for p in payloads:
            state = dict(p["state"])
            for k, n in longest.items():
                pool = state[k]
                if pool.dim() == 1:
                    state[k] = torch.cat([pool, pool.new_zeros(n - pool.numel())])
            padded.append({**p, "state": state})
        return stack_runs(padded)

    def build(self, state: dict[str, torch.Tensor], shared: dict[str, torch.Tensor]) -> Any:
        """The config's agents with the saved state loaded."""
        agent = build_neorl(self.config, self.run_ids, shared, self.device)
        fresh = agent.state_dict()
        expected = {k: v for k, v in fresh.items() if k not in SHARED and k not in NOT_SAVED}
        for name, layer in agent.layers.items():
            # Either layout loads into either (the layer converts): a sparse state's pool has
            # the length of its longest run's, a dense one the full layout's.
            weights, rows = f"layers.{name}.weights", f"layers.{name}.rows"
            R = len(self.run_ids)
            if rows in state:
                given = state[weights]
                length = given.shape[1] if given.dim() == 2 else 0
                expected[weights] = torch.zeros(R, length, dtype=torch.float32)
                expected[rows] = torch.zeros(R, layer.num_features, dtype=torch.long)
            else:
                expected.pop(rows, None)
                expected[weights] = torch.zeros(R, layer.num_parameters(), dtype=torch.float32)
        self.fit(expected, state)
        unsaved = {k: fresh[k] for k in NOT_SAVED if k in fresh}
        agent.load_state_dict({**state, **{k: shared[k] for k in SHARED}, **unsaved})
        return agent

    @property
    def agent(self) -> NeoRLAgent:
        """The NeoRLAgent."""
        return self.policy

    @property
    def learning(self) -> bool:
        """Whether :meth:`learn` updates the OVFs."""
        return self.policy.learning

    @learning.setter
    def learning(self, value: bool) -> None:
        self.policy.learning = bool(value)

    def learn(self, batch: TensorDictBase) -> None:
        """Learn from a collector batch [R, T], as in training."""
        self.policy.learn(batch)

    def set_desire(self, desire: Sequence[float]) -> None:
        """Replace the desire (green, red) of every run, at once."""
        self.policy.set_desire(desire)

    @torch.no_grad()
    def values_at(self, run: int, states: TensorDictBase) -> torch.Tensor:
        """Run ``run``'s desire-weighted action values [N, A] at N states.

        Every state gets run ``run``'s desire; the creeps of each state set its own desire.
        """
        agent = self.policy
        N = states.shape[0]
        total = torch.zeros(N, agent.num_actions)
        desire_by_kind = agent.desire_by_kind[run : run + 1].expand(N, 2)
        for m in agent.modalities:
            layer = agent.layers[m.name]
            if m.desire_source == "elements":
                tiles, desire = m.desire(states, desire_by_kind)  # [N, S, D]
            else:  # anticipated: the run's learned reward per tile, the same at every state
                one = TensorDict({}, batch_size=[agent.num_runs])
                all_tiles, all_desire = agent.desire(m, one)
                tiles = all_tiles[run : run + 1].expand(N, *all_tiles.shape[1:])
                desire = all_desire[run : run + 1].expand(N, *all_desire.shape[1:])
            phi = m.features(states)  # [N, S, n]
            q = _run_values(layer, run, phi, tiles)  # [N, S, D, A]
            total += torch.einsum("nsda,nsd->na", q, desire.to(q.dtype))
        return total


def _run_values(layer: Any, run: int, phi: torch.Tensor, tiles: torch.Tensor) -> torch.Tensor:
    """Run ``run``'s values [N, S, D, A] of the OVFs ``tiles`` [N, S, D] at points phi [N, S, n].

    Only the OVFs asked for are read (the few tiles of the elements, for element desire).
    """
    phi, tiles = phi.to(layer.device), tiles.to(layer.device)
    runs = torch.full(tiles.shape, run, dtype=torch.long, device=layer.device)
    return layer.values_at(runs, phi, tiles).cpu()


def agent_position_states(snapshot: TensorDictBase, points: torch.Tensor) -> TensorDictBase:
    """N copies of one world state with the agent at each of ``points`` [N, 2]."""
    N = points.shape[0]
    placed = snapshot.expand(N).clone()
    placed.set(keys.AGENT_POSITION, points.to(placed.get(keys.AGENT_POSITION).dtype))
    return placed
