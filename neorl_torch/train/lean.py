"""The trainer's lean loop: neoRL agents on the WaterWorld engine without per-step TensorDicts.

The torchrl env and Collector stay the public face of training (and the loop for every other
setup); for the common case, PC and/or OVC agents with element desire on ``WaterWorldTorchEnv``,
:class:`NeoRLTrainer` drives the env's batched engine directly instead. Each step is three
compiled calls (choose the actions from the bodies, step the worlds, read the arrived states) and
each batch one TD update per modality, on the same numbers in the same order as the Collector
loop, so actions, weights and rewards are identical to the bit (``tests/test_lean.py`` runs both).
Per step that saves the env wrapper, the Collector and some twenty small tensor calls of the agent
(about 1 ms at B = 100 on the machine of the README).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

from neorl_torch.agent.policy import LearnStats, NeoRLAgent
from neorl_torch.envs.torchrl_env import WaterWorldTorchEnv
from neorl_torch.nres.modalities import ObjectVectorCells, PlaceCells
from neorl_torch.nres.tile_map import ConjunctiveMap, MultiResolutionMap
from neorl_torch.train import _lean_kernels as kernels

_PC, _OVC = 0, 1


def lean_supported(env: Any, agent: Any) -> bool:
    """Whether :class:`LeanLoop` can stand in for the Collector loop with these parts."""
    return lean_unsupported_reason(env, agent) is None


def lean_unsupported_reason(env: Any, agent: Any) -> str | None:
    """Why :class:`LeanLoop` cannot stand in for the Collector loop with these parts (None: it can).

    It needs the WaterWorld torchrl env on the CPU and a neoRL agent whose modalities are place
    cells and/or object vector cells with element desire on the numba backend; their extra
    feature maps, if any, are the velocity maps of ``velocity_resolutions`` and
    ``velocity_tiles``. An exploration bonus is supported.
    """
    if type(env) is not WaterWorldTorchEnv:
        return f"the env is a {type(env).__name__}, the kernels know WaterWorldTorchEnv only"
    if env.device.type != "cpu":
        return f"the env's outputs are on {env.device}, the kernels run on the CPU"
    if type(agent) is not NeoRLAgent:
        return f"the agent is a {type(agent).__name__}, the kernels know NeoRLAgent only"
    if env.engine.physics != "numba":
        return "the env's engine runs the pymunk reference"
    kinds = [type(m) for m in agent.modalities]
    if len(kinds) > 2 or len(set(kinds)) != len(kinds):
        return "the kernels know one place-cell and one object-vector modality at most"
    for m in agent.modalities:
        if type(m) not in (PlaceCells, ObjectVectorCells):
            return f"modality {m.name!r} is a {type(m).__name__}, the kernels know place cells " \
                   f"and object vector cells only"
        if any(not _velocity_map(x, m) for x in m.extra_maps):
            return f"modality {m.name!r} has an extra map the kernels do not know"
        streams = 1 if type(m) is PlaceCells else m.num_streams
        if agent.exploration_bonus and streams * agent.layers[m.name].num_slots >= 256:
            # the kernel sums novelties in torch's order only below 256 terms
            return f"modality {m.name!r}'s exploration bonus sums 256 terms or more"
        if m.desire_source != "elements":
            return f"modality {m.name!r} desires {m.desire_source!r}, the kernels know element " \
                   f"desire only"
        if agent.layers[m.name].backend != "numba":
            return f"modality {m.name!r}'s OVF layer runs the torch reference"
    return None


def _velocity_map(extra: Any, modality: Any) -> bool:
    """Whether an extra map is one of the velocity maps of ``_SelfMotion`` (the kernels know)."""
    if type(extra) is MultiResolutionMap:
        return True
    return type(extra) is ConjunctiveMap and extra.position is modality.navigation_map


def _extra_tables(modality: Any) -> tuple[np.ndarray, np.ndarray]:
    """The extra map blocks of a modality for ``_lean_kernels._extra_features``: [E, 4], [E, 5]."""
    rows_int, rows_float = [], []
    start = modality.navigation_map.num_features
    for m in modality.extra_maps:
        tiles = m.velocity if isinstance(m, ConjunctiveMap) else m
        kind = 1 if isinstance(m, ConjunctiveMap) else 0
        for i in range(m.num_resolutions):
            n = tiles.resolutions[0] if kind else tiles.resolutions[i]
            rows_int.append([kind, n, i, start + int(m.offsets[i])])
            rows_float.append([float(n), *tiles.lo.tolist(), *tiles._span.tolist()])
        start += m.num_features
    return (np.array(rows_int, dtype=np.int64).reshape(-1, 4),
            np.array(rows_float, dtype=np.float64).reshape(-1, 5))


def _map_tables(modality: Any) -> tuple[np.ndarray, ...]:
    nav = modality.navigation_map
    return (
        nav.lo.numpy().astype(np.float64),
        nav._span.numpy().astype(np.float64),
        np.array(nav.resolutions, dtype=np.float64),
        np.array(nav.resolutions, dtype=np.int64),
        nav.offsets.numpy().astype(np.int64),
    )


def _layer_tables(layer: Any) -> tuple[np.ndarray, ...]:
    """What ``kernels.act`` reads of a layer; taken anew each batch (a sparse pool grows)."""
    t = layer._tables
    return (layer.weights.numpy(), layer.rows.numpy(), t["width"], t["k0"], t["tile_blocks"])


class LeanLoop:
    """Collects and learns batches of T steps for R runs straight on the engine.

    Built where the trainer would build its Collector: it resets the worlds (unless a restored
    world state is pending) and counts one step of the agents' random counter, as the
    Collector's probe of the policy does, so the two loops draw the same numbers.

    Args:
        env (WaterWorldTorchEnv): the batched env; its engine is stepped directly.
        agent (NeoRLAgent): the agents (see :func:`lean_supported`).
        steps_per_batch (int): T.
    """

    def __init__(self, env: WaterWorldTorchEnv, agent: NeoRLAgent, steps_per_batch: int) -> None:
        if not lean_supported(env, agent):
            raise ValueError("LeanLoop needs WaterWorldTorchEnv and PC/OVC element-desire agents")
        self.env, self.agent, self.T = env, agent, steps_per_batch
        engine = self.engine = env.engine
        R, C, T = engine.num_worlds, engine.num_creeps, steps_per_batch
        if getattr(env, "_resume_pending", False):
            env._resume_pending = False  # a restored world state stands in for the reset
        else:
            engine.reset()
        agent._steps_taken += 1  # the Collector's probe call of the policy
        self.order = np.full(2, -1, dtype=np.int64)
        empty_i, empty_f = np.zeros(0, dtype=np.int64), np.zeros(0)
        self.pc = self.ovc = None
        for slot, m in enumerate(agent.modalities):
            code = _PC if isinstance(m, PlaceCells) else _OVC
            self.order[slot] = code
            M = agent.layers[m.name].num_slots  # resolutions of all the modality's maps
            S = 1 if code == _PC else C
            parts = {
                "modality": m,
                "layer": agent.layers[m.name],
                "map": _map_tables(m),
                "extra": _extra_tables(m),
                "counts": (agent.layers[m.name].update_counts.numpy()
                           if agent.exploration_bonus else np.zeros((R, 0), dtype=np.float32)),
                "phi": torch.zeros(R, T, S, M, dtype=torch.long),
                "next_phi": torch.zeros(R, T, S, M, dtype=torch.long),
                "valid": torch.zeros(R, T, S, dtype=torch.bool),
            }
            if code == _PC:
                self.pc = parts
            else:
                self.ovc = parts
        blank_map = (np.zeros(2), np.ones(2), empty_f, empty_i, empty_i)
        self._blank_layer = (np.zeros((R, 0), dtype=np.float32), np.zeros((R, 0), dtype=np.int64),
                             empty_i, empty_i, np.zeros((0, 1), dtype=np.int64))
        blank_phi = np.zeros((R, T, 0, 0), dtype=np.int64)
        blank_valid = np.zeros((R, T, 0), dtype=bool)
        self._pc_map = self.pc["map"] if self.pc else blank_map
        self._ovc_map = self.ovc["map"] if self.ovc else blank_map
        blank_extra = (np.zeros((0, 4), dtype=np.int64), np.zeros((0, 5)))
        self._pc_extra = self.pc["extra"] if self.pc else blank_extra
        self._ovc_extra = self.ovc["extra"] if self.ovc else blank_extra
        blank_counts = np.zeros((R, 0), dtype=np.float32)
        self._pc_counts = self.pc["counts"] if self.pc else blank_counts
        self._ovc_counts = self.ovc["counts"] if self.ovc else blank_counts
        if self.ovc:
            ovc = self.ovc["modality"]
            self._ovc_origin = (ovc._origin_tiles.numpy().astype(np.int64),
                                ovc._origin_shares.numpy().astype(np.float32))
        else:
            self._ovc_origin = (empty_i, np.zeros(0, dtype=np.float32))
        self._out = {}
        for name, parts in (("pc", self.pc), ("ovc", self.ovc)):
            for field in ("phi", "next_phi"):
                self._out[f"{name}_{field}"] = parts[field].numpy() if parts else blank_phi
            self._out[f"{name}_valid"] = parts["valid"].numpy() if parts else blank_valid
        self.actions = torch.zeros(R, T, dtype=torch.long)
        self.rewards = np.zeros((R, T))
        self.green = np.zeros((R, T), dtype=np.int64)
        self.red = np.zeros((R, T), dtype=np.int64)
        self._keys = agent._keys.numpy()
        self._last_events = None
        # The agent's options of the desire-weighted sum (ones and inf when off: the same sums).
        weights = agent.resolution_weights
        self._res_weight = {}
        for name, parts in (("pc", self.pc), ("ovc", self.ovc)):
            M = parts["modality"].navigation_map.num_resolutions if parts else 0
            self._res_weight[name] = (
                np.ones(M, dtype=np.float32) if weights is None or not parts
                else weights.numpy().astype(np.float32)
            )
        if self.ovc:
            ovc = self.ovc["modality"]
            self._ovc_tile_res = ovc.navigation_map.resolution_of_feature()[
                ovc._origin_tiles].numpy().astype(np.int64)
        else:
            self._ovc_tile_res = empty_i
        radius = agent.aversion_radius
        self._aversion_radius2 = np.float32(np.inf if radius is None else radius * radius)

    def next_batch(self) -> tuple[LearnStats, np.ndarray, np.ndarray, np.ndarray]:
        """Collect T steps and learn from them.

        Returns:
            The learning stats, and the batch's reward, green and red catches per run and step,
            each [R, T].
        """
        agent, engine = self.agent, self.engine
        counter = int(agent._steps_taken)
        actions = self.actions.numpy()
        o = self._out
        pc_map, ovc_map = self._pc_map, self._ovc_map
        pc_n = pc_map[2]
        pc_layer = _layer_tables(self.pc["layer"]) if self.pc else self._blank_layer
        ovc_layer = _layer_tables(self.ovc["layer"]) if self.ovc else self._blank_layer
        for t in range(self.T):
            corner = bool(pc_n.size) and kernels.pc_on_grid_line(
                engine._bodies, engine._origin, pc_map[0], pc_map[1], pc_n
            )
            kernels.act(
                engine._bodies, engine._origin, engine._creep_kind,
                agent.desire_by_kind.numpy(), self._keys, counter, agent.epsilon,
                agent.num_actions, self.order, corner,
                pc_layer[0], *pc_map, *pc_layer[1:],
                ovc_layer[0], *ovc_map, *ovc_layer[1:], *self._ovc_origin,
                t, actions, o["pc_phi"], o["ovc_phi"], self._res_weight["pc"],
                self._res_weight["ovc"], self._ovc_tile_res, self._aversion_radius2,
                agent.aversion_balance, *self._pc_extra, *self._ovc_extra,
                agent.exploration_bonus, self._pc_counts, self._ovc_counts,
            )
            counter += 1
            events = engine._step_compiled(actions[:, t])
            kernels.arrived(
                engine._bodies, engine._origin, events.caught, events.contact_position,
                events.contact_kind, events.reward, events.board_reset,
                *pc_map, *ovc_map, t, o["pc_next_phi"], o["ovc_next_phi"], o["pc_valid"],
                o["ovc_valid"], self.rewards, self.green, self.red, *self._pc_extra,
                *self._ovc_extra,
            )
            self._last_events = events
        agent._steps_taken.fill_(counter)
        return self._learn(), self.rewards, self.green, self.red

    def _learn(self) -> LearnStats:
        agent = self.agent
        if not agent.learning:
            return LearnStats({m.name: torch.zeros(agent.num_runs) for m in agent.modalities}, 0)
        errors = {}
        transitions = {}
        for parts in (self.pc, self.ovc):
            if parts is None:
                continue
            errors[parts["modality"].name] = parts["layer"].td_update(
                parts["phi"], self.actions, parts["next_phi"], parts["valid"], agent.alpha,
                agent.gamma,
            )
            if agent.replay_batches:
                # The loop reuses its buffers: the replay history keeps copies.
                transitions[parts["modality"].name] = tuple(
                    x.clone() for x in (parts["phi"], self.actions, parts["next_phi"],
                                        parts["valid"])
                )
        if agent.replay_batches:
            agent._replay({m.name: transitions[m.name] for m in agent.modalities})
        return LearnStats({m.name: errors[m.name] for m in agent.modalities}, self.T)

    def last_state(self) -> TensorDictBase:
        """The state the last step arrived in, with the env's keys (for value maps)."""
        state = self.env._state(self._last_events)
        return TensorDict(state, batch_size=self.env.batch_size)

    def close(self) -> None:
        """Nothing to release (the Collector loop shuts its collector down)."""
