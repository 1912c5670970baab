"""The neoRL agent: desire-weighted OVFs over NRES modalities, for R independent runs at once.

Behaviour (docs/design.md, "Behaviour from desire"): each modality makes its streams; each stream's
desire over tiles weights the OVFs of those tiles; the agent acts greedily on the sum over
modalities, streams, resolutions and tiles, ties broken at random, with a small exploration rate.
Learning ("TD learning of the OVFs"): every OVF of a modality learns off-policy from every
transition of every stream of that modality, whatever the agent was doing; reward plays no part in
it. Desire is an input and can be replaced at any moment without touching the OVFs.

Randomness is counter-based per run (:mod:`neorl_torch.agent.random`): a run behaves the same
whichever runs share its batch.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

from neorl_torch import keys
from neorl_torch.agent import random as counter_random
from neorl_torch.agent.ovf import (
    BACKEND_IMPLEMENTATIONS,
    OVFLayer,
    check_device,
    check_numba_backend,
)
from neorl_torch.compiled import from_alias
from neorl_torch.nres.modalities import Modality

#: Tensordict key of the agent's action values [R, A] (written by forward, for logging).
ACTION_VALUE = "action_value"
#: Tensordict key (nested by modality name) of the active features [R, S, n] of the state an
#: action was chosen in; learning reads them instead of recomputing them.
FEATURES = "features"


@dataclass
class LearnStats:
    """What one :meth:`NeoRLAgent.learn` call did, per modality.

    Attributes:
        abs_td_error (dict[str, Tensor [R]]): mean |delta| per run.
        transitions (int): transitions per stream learned from (T of the batch).
    """

    abs_td_error: dict[str, torch.Tensor]
    transitions: int


#: How a learned anticipated reward becomes desire (see ``NeoRLAgent``'s ``anticipation``).
ANTICIPATIONS = ("raw", "resolution-max")


class NeoRLAgent(TensorDictModuleBase):
    """R independent neoRL agents over one or more modalities.

    Args:
        modalities (sequence of Modality): e.g. ``[PlaceCells(), ObjectVectorCells()]``.
        num_runs (int): R.
        coupling (str): ``"per-map"`` or ``"all-maps"`` (see :mod:`neorl_torch.agent.ovf`).
        alpha (float): TD step size, in (0, 1].
        gamma (float): discount of the OVFs, in [0, 1).
        epsilon (float): exploration rate: probability of a uniformly random action, in [0, 1].
        desire (sequence of float): desire for each element kind (green, red), the anticipated
            reward; default ``(1.0, -1.0)``.
        seed (int): seed of the agents' randomness; run r draws from (seed, run_ids[r]).
        run_ids (sequence of int, optional): run indices, default ``0..R-1``.
        num_actions (int): A.
        backend (str, optional): deprecated alias of ``implementation`` (``"auto"``,
            ``"numba"`` or ``"torch"``, as :class:`~neorl_torch.agent.ovf.OVFLayer` takes it).
        device (str): where the OVF weights live and compute: ``"cpu"``, or a CUDA device with
            the torch backend (features, desire and actions stay on the CPU, with the env).
        anticipation (str): how a learned anticipated reward becomes desire: ``"raw"`` (the
            mean reward on arriving in each tile) or ``"resolution-max"`` (divided by the
            largest of its resolution, so that every resolution's most rewarding tile weighs 1,
            like the tiles of an element).
        resolution_weights (sequence of float, optional): weight of each resolution's OVFs in
            the desire-weighted sum, in the order of the modalities' resolutions (every modality
            must have that many); None weighs every resolution 1 (the paper's sum).
        aversion_radius (float, optional): an element with negative desire counts only while
            the agent is within this distance (px) of it, so aversion acts near the element
            and not across the arena; None lets it act everywhere (the paper's rule). Read by
            element modalities that know their elements' distances (PC, OVC).
        aversion_balance (bool): where the negative desires of a state's creeps sum (in
            magnitude) beyond its positive ones, scale them by positive / negative, so that
            aversion never outweighs attraction (two reds at -1 and a green at +1 weigh -0.5
            each); False (the paper's rule) sums desires as they are. Read by PC and OVC.
        replay_batches (int): after learning a batch, learn the last ``replay_batches`` batches
            (this one included) once more, newest first and each backwards in time, so that a
            value reached at the end of a path flows back along it at once (a Dyna-style replay
            of real transitions); 0 (the paper's agent) replays nothing.
        step_size (str): option, ``"constant"`` (alpha) or ``"count"``: a (feature, action)
            row's n-th TD update steps by ``max(alpha, 1 / n)``, so a tile seen a few times
            already holds the mean of its targets instead of alpha of them.
        exploration_bonus (float): option, b >= 0: act greedily on the desire-weighted values
            plus ``b / sqrt(1 + n)`` per action, n the TD updates so far of the state's
            (feature, action) rows (averaged over them; needs ``step_size="count"``, which
            keeps the counts); 0 (the paper's agent) adds nothing.
        implementation (str, optional): ``"compiled"`` or ``"reference"`` OVF layers
            (:mod:`neorl_torch.compiled`); None: the process default.
        ovf_storage (str): layout of the OVF weights, ``"dense"`` (every feature row held),
            ``"sparse"`` (only the rows a run has written) or ``"auto"`` (the faster layout,
            dense for every agent measured so far: :func:`ovf_storage_for`); the
            same values either way (:mod:`neorl_torch.agent.ovf`).

    Reads the world-state keys its modalities need and writes ``"action"`` (LongTensor [R]),
    ``"action_value"`` ([R, A]) and ``("features", <modality>)`` ([R, S, n]).
    """

    def __init__(
        self,
        modalities: Sequence[Modality],
        num_runs: int,
        coupling: str = "per-map",
        alpha: float = 0.05,
        gamma: float = 0.99,
        epsilon: float = 0.02,
        desire: Sequence[float] = (1.0, -1.0),
        seed: int = 0,
        run_ids: Sequence[int] | None = None,
        num_actions: int = 4,
        backend: str | None = None,
        anticipation: str = "raw",
        resolution_weights: Sequence[float] | None = None,
        aversion_radius: float | None = None,
        replay_batches: int = 0,
        aversion_balance: bool = False,
        device: str = "cpu",
        step_size: str = "constant",
        exploration_bonus: float = 0.0,
        implementation: str | None = None,
        ovf_storage: str = "auto",
    ) -> None:
        super().__init__()
        if ovf_storage not in OVF_STORAGES:
            raise ValueError(
                f"ovf_storage must be one of {OVF_STORAGES}, got ovf_storage={ovf_storage!r}"
            )
        implementation = from_alias(implementation, "backend", backend, BACKEND_IMPLEMENTATIONS)
        if backend == "numba":
            check_numba_backend(backend, check_device(device))
        if not modalities:
            raise ValueError("modalities must name at least one modality, got none")
        names = [m.name for m in modalities]
        if len(set(names)) != len(names):
            raise ValueError(f"modality names must be distinct, got {names}")
        _check_unit("alpha", alpha, low_open=True)
        _check_unit("epsilon", epsilon)
        if isinstance(gamma, bool) or not (isinstance(gamma, (int, float)) and 0 <= gamma < 1):
            raise ValueError(f"gamma must be a number in [0, 1), got gamma={gamma!r}")
        self.modalities = tuple(modalities)
        self.num_runs, self.num_actions = num_runs, num_actions
        self.alpha, self.gamma, self.epsilon = float(alpha), float(gamma), float(epsilon)
        if anticipation not in ANTICIPATIONS:
            raise ValueError(
                f"anticipation must be 'raw' or 'resolution-max', got anticipation={anticipation!r}"
            )
        self.anticipation = anticipation
        self.resolution_weights = _check_resolution_weights(resolution_weights, modalities)
        if aversion_radius is not None and not (
            isinstance(aversion_radius, (int, float)) and not isinstance(aversion_radius, bool)
            and 0 < aversion_radius < float("inf")
        ):
            raise ValueError(
                f"aversion_radius must be a number > 0 (px) or None, got "
                f"aversion_radius={aversion_radius!r}"
            )
        self.aversion_radius = None if aversion_radius is None else float(aversion_radius)
        if not isinstance(aversion_balance, bool):
            raise ValueError(f"aversion_balance must be True or False, got {aversion_balance!r}")
        self.aversion_balance = aversion_balance
        if not isinstance(replay_batches, int) or isinstance(replay_batches, bool) \
                or replay_batches < 0:
            raise ValueError(
                f"replay_batches must be an integer >= 0, got replay_batches={replay_batches!r}"
            )
        self.replay_batches = replay_batches
        if isinstance(exploration_bonus, bool) or not isinstance(exploration_bonus, (int, float)) \
                or not 0 <= exploration_bonus < float("inf"):
            raise ValueError(
                f"exploration_bonus must be a number >= 0, got "
                f"exploration_bonus={exploration_bonus!r}"
            )
        if exploration_bonus and step_size != "count":
            raise ValueError(
                f"exploration_bonus={exploration_bonus!r} reads the update counts that "
                f"step_size='count' keeps; got step_size={step_size!r}"
            )
        self.exploration_bonus = float(exploration_bonus)
        #: The last batches' transitions per modality, for replay (saved with the state dict).
        self._history: list[dict[str, tuple[torch.Tensor, ...]]] = []
        self.layers = nn.ModuleDict(
            {
                m.name: OVFLayer(
                    m.navigation_map, m.extra_maps, coupling=coupling, num_runs=num_runs,
                    num_actions=num_actions, device=device, step_size=step_size,
                    implementation=implementation, storage=ovf_storage_for(ovf_storage),
                )
                for m in modalities
            }
        )
        self.coupling = coupling
        # Anticipated reward per tile (sum and count of rewards on arriving in the tile), for the
        # modalities whose desire is learned rather than given by elements.
        for m in modalities:
            if m.desire_source == "anticipated":
                K = m.navigation_map.num_features
                self.register_buffer(
                    f"reward_sum_{m.name}", torch.zeros(num_runs, K, dtype=torch.float64)
                )
                self.register_buffer(
                    f"reward_count_{m.name}", torch.zeros(num_runs, K, dtype=torch.float64)
                )
        self.register_buffer("desire_by_kind", torch.zeros(num_runs, 2))
        self.set_desire(desire)
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got seed={seed!r}")
        run_ids = list(range(num_runs)) if run_ids is None else list(run_ids)
        if len(run_ids) != num_runs:
            raise ValueError(f"run_ids must have {num_runs} entries, got {len(run_ids)}")
        if any(isinstance(i, bool) or not isinstance(i, (int, np.integer)) or i < 0
               for i in run_ids) or len(set(run_ids)) != len(run_ids):
            raise ValueError(
                f"run_ids must be {num_runs} distinct non-negative integers, got {run_ids}"
            )
        self.register_buffer("_keys", counter_random.run_keys(seed, run_ids, "agent"))
        self.register_buffer("_steps_taken", torch.zeros((), dtype=torch.long))
        self.learning = True
        in_keys = []
        for m in modalities:
            in_keys += [k for k in m.in_keys if k not in in_keys]
        self.in_keys = in_keys
        self.out_keys = [keys.ACTION, ACTION_VALUE, *((FEATURES, m.name) for m in modalities)]

    # ------------------------------------------------------------------ desire
    def set_desire(self, desire: Sequence[float] | torch.Tensor) -> None:
        """Replace what the agents desire, at once, without touching the OVFs.

        Args:
            desire: per kind (green, red), ``[2]`` for all runs or ``[R, 2]`` per run. For
                example ``(0.0, 1.0)`` makes red desirable and green indifferent; ``(0, 0)``
                desires nothing (the agent then acts at random).
        """
        try:
            value = torch.as_tensor(desire, dtype=torch.float32)
        except (TypeError, ValueError, RuntimeError):
            raise ValueError(
                f"desire must be numbers, [2] (green, red) or [R={self.num_runs}, 2], got "
                f"desire={desire!r}"
            ) from None
        if value.shape not in ((2,), (self.num_runs, 2)) or not torch.isfinite(value).all():
            raise ValueError(
                f"desire must be finite, [2] (green, red) or [R={self.num_runs}, 2], got "
                f"{value.tolist() if value.numel() <= 8 else tuple(value.shape)}"
            )
        self.desire_by_kind.copy_(value.expand(self.num_runs, 2))

    # ------------------------------------------------------------------ behaviour
    def anticipated_reward(self, name: str) -> torch.Tensor:
        """A modality's learned anticipated reward per tile, [R, K].

        It is the mean reward received on arriving in the tile (0 where none was seen).
        """
        total = getattr(self, f"reward_sum_{name}")
        count = getattr(self, f"reward_count_{name}")
        return (total / count.clamp_min(1.0)).to(torch.float32)

    def desire(
        self, modality: Modality, state: TensorDictBase
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(tiles [R, S, D], desire [R, S, D]) of a modality's streams.

        Element desires weight each element by ``desire_by_kind`` of its kind; an anticipated
        desire is the learned per-tile reward times ``desire_by_kind[:, 0]`` (the desire for
        reward: 0 switches purposive behaviour off, as in a latent-learning phase).
        """
        if modality.desire_source == "elements":
            if self.aversion_radius is None and not self.aversion_balance:
                tiles, value = modality.desire(state, self.desire_by_kind)
            else:
                tiles, value = modality.desire(
                    state, self.desire_by_kind, aversion_radius=self.aversion_radius,
                    aversion_balance=self.aversion_balance,
                )
            return tiles, self._weigh_resolutions(modality, tiles, value)
        K, S = modality.navigation_map.num_features, modality.num_streams
        value = self.anticipated_reward(modality.name)  # [R, K]
        if self.anticipation == "resolution-max":
            # Each resolution's most rewarding tile weighs 1, as an element's tiles do: the
            # coarse maps then guide from afar instead of being drowned by their low means.
            block = modality.navigation_map.resolution_of_feature().expand(self.num_runs, K)
            top = torch.zeros(self.num_runs, modality.navigation_map.num_resolutions)
            top = top.scatter_reduce(1, block, value, reduce="amax", include_self=True)
            value = value / torch.gather(top, 1, block).clamp_min(1e-12)
        value = value * self.desire_by_kind[:, :1]
        tiles = torch.arange(K).expand(self.num_runs, S, K)
        value = value.unsqueeze(1).expand(self.num_runs, S, K)
        return tiles, self._weigh_resolutions(modality, tiles, value)

    def _weigh_resolutions(
        self, modality: Modality, tiles: torch.Tensor, value: torch.Tensor
    ) -> torch.Tensor:
        """Desire [R, S, D] times the weight of each tile's resolution (unchanged if None)."""
        if self.resolution_weights is None:
            return value
        weight = self.resolution_weights[modality.navigation_map.resolution_of_feature()]
        return value * weight[tiles].to(value.dtype)

    @torch.no_grad()
    def action_values(
        self, state: TensorDictBase, features: dict[str, torch.Tensor] | None = None
    ) -> torch.Tensor:
        """Desire-weighted action values [R, A] summed over modalities.

        Args:
            state: world states [R].
            features (dict, optional): filled with each modality's active features [R, S, n].
        """
        total = torch.zeros(self.num_runs, self.num_actions)
        for m in self.modalities:
            tiles, desire = self.desire(m, state)
            phi = m.features(state)
            if features is not None:
                features[m.name] = phi
            total += self.layers[m.name].action_values(phi, tiles, desire)
        return total

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Choose an action per run: greedy on the desire-weighted OVFs, ties at random.

        With ``exploration_bonus`` b > 0 the greedy choice is on the values plus b times each
        action's novelty here (:meth:`_novelty`), a count-based bonus in the spirit of UCB and
        MBIE-EB: an action that keeps the agent where it is (pushing into a wall) is counted up
        at every step, so the untried ones win within a few steps instead of waiting for its
        value to decay.
        """
        if tensordict.batch_size[:1] != torch.Size([self.num_runs]) or tensordict.batch_dims != 1:
            raise ValueError(
                f"the agent holds R={self.num_runs} runs and acts on world states [R], got "
                f"batch_size {tuple(tensordict.batch_size)} (an env of that many worlds?)"
            )
        features: dict[str, torch.Tensor] = {}
        q = self.action_values(tensordict, features)
        # The greedy choice may add an exploration bonus; the logged action values never do.
        choice = q + self.exploration_bonus * self._novelty(features) \
            if self.exploration_bonus else q
        u = counter_random.uniform(self._keys, int(self._steps_taken), self.num_actions + 2)
        self._steps_taken += 1
        A = self.num_actions
        best = choice == choice.amax(dim=-1, keepdim=True)
        greedy = torch.argmax(best * (1.0 + u[:, :A]), dim=-1)
        explore = u[:, A] < self.epsilon
        random_action = (u[:, A + 1] * A).long().clamp_max(A - 1)
        action = torch.where(explore, random_action, greedy)
        tensordict.set(keys.ACTION, action)
        tensordict.set(ACTION_VALUE, q)
        # The features of x travel with the transition, so learning need not compute them again
        # (for a latent modality that saves encoding every observation twice).
        for name, phi in features.items():
            tensordict.set((FEATURES, name), phi)
        return tensordict

    def _novelty(self, features: dict[str, torch.Tensor]) -> torch.Tensor:
        """How untried each action is here, [R, A] in (0, 1].

        The mean over modalities, streams and feature blocks of ``1 / sqrt(1 + n)``, n the TD
        updates so far of the (active feature, action) row: 1 for an action never tried here.
        """
        total = torch.zeros(self.num_runs, self.num_actions)
        A = self.num_actions
        for name, phi in features.items():
            counts = self.layers[name].update_counts  # [R, F * A]
            rows = (phi.unsqueeze(-1) * A + torch.arange(A)).reshape(self.num_runs, -1)
            n = torch.gather(counts, 1, rows).reshape(*phi.shape, A)  # [R, S, n, A]
            total += (1.0 + n).rsqrt().mean(dim=(1, 2))
        return total / len(features)

    # ------------------------------------------------------------------ learning
    @torch.no_grad()
    def learn(self, batch: TensorDictBase) -> LearnStats:
        """Learn from a collector batch [R, T] (with ``"next"``), in time order.

        Does nothing but report zeros while ``learning`` is False.
        """
        if batch.batch_dims != 2 or batch.batch_size[0] != self.num_runs:
            raise ValueError(
                f"learn needs a batch [R={self.num_runs}, T], got batch_size "
                f"{tuple(batch.batch_size)}"
            )
        T = batch.batch_size[1]
        errors = {}
        if not self.learning:
            return LearnStats({m.name: torch.zeros(self.num_runs) for m in self.modalities}, 0)
        missing = [k for k in (keys.NEXT, keys.ACTION) if k not in batch.keys()]
        if missing:
            raise ValueError(
                f"learn needs a batch of transitions with {missing} (a collector batch or an env "
                f"rollout), got keys {sorted(map(str, batch.keys()))}"
            )
        next_state = batch.get(keys.NEXT)
        actions = batch.get(keys.ACTION)
        transitions: dict[str, tuple[torch.Tensor, ...]] = {}
        for m in self.modalities:
            key = (FEATURES, m.name)
            phi = batch.get(key) if key in batch.keys(include_nested=True) else m.features(batch)
            next_phi, valid = m.next_features(batch, next_state)
            errors[m.name] = self.layers[m.name].td_update(
                phi, actions, next_phi, valid, self.alpha, self.gamma
            )
            transitions[m.name] = (phi, actions, next_phi, valid)
            if m.desire_source == "anticipated":
                self._learn_anticipated(m, next_phi, valid, next_state.get(keys.REWARD))
        if self.replay_batches:
            self._replay(transitions)
        return LearnStats(errors, T)

    def _replay(self, transitions: dict[str, tuple[torch.Tensor, ...]]) -> None:
        """Learn the last ``replay_batches`` batches again, newest first, each backwards."""
        self._history = [*self._history, transitions][-self.replay_batches :]
        for past in reversed(self._history):
            for name, (phi, actions, next_phi, valid) in past.items():
                self.layers[name].td_update(
                    phi.flip(1), actions.flip(1), next_phi.flip(1), valid.flip(1), self.alpha,
                    self.gamma,
                )

    def get_extra_state(self) -> torch.Tensor:
        """The replay history packed in one int64 tensor (empty without replay).

        A resumed run then replays what the uninterrupted one would. Layout: the number of
        batches, then per batch and modality (in the agent's order) the rank and shape of each
        of its four tensors (phi, actions, next_phi, valid), then all their values.
        """
        header, data = [len(self._history)], []
        for past in self._history:
            for m in self.modalities:
                for x in past[m.name]:
                    header += [x.dim(), *x.shape]
                    data.append(x.reshape(-1).to(torch.long))
        if not self._history:
            return torch.zeros(0, dtype=torch.long)
        return torch.cat([torch.tensor(header, dtype=torch.long), *data])

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        """As ``nn.Module.load_state_dict``, also for a state dict saved before replay existed.

        One without ``_extra_state`` loads as one with no replay history.
        """
        if "_extra_state" not in state_dict:
            state_dict = {**state_dict, "_extra_state": torch.zeros(0, dtype=torch.long)}
        return super().load_state_dict(state_dict, strict=strict, assign=assign)

    def set_extra_state(self, state: torch.Tensor) -> None:
        """Restore :meth:`get_extra_state`."""
        self._history = []
        if state.numel() == 0:
            return
        values = state.tolist()
        batches, i = values[0], 1
        shapes = []
        for _ in range(batches * len(self.modalities) * 4):
            rank = values[i]
            shapes.append(values[i + 1 : i + 1 + rank])
            i += 1 + rank
        flat, shapes = state[i:], iter(shapes)
        for _ in range(batches):
            past = {}
            for m in self.modalities:
                parts = []
                for dtype in (torch.long, torch.long, torch.long, torch.bool):
                    shape = next(shapes)
                    size = int(torch.Size(shape).numel())
                    parts.append(flat[:size].reshape(shape).to(dtype))
                    flat = flat[size:]
                past[m.name] = tuple(parts)
            self._history.append(past)

    def _learn_anticipated(
        self, modality: Modality, next_phi: torch.Tensor, valid: torch.Tensor, reward: torch.Tensor
    ) -> None:
        """Count the reward of every valid transition on the tiles x' lies in (all resolutions)."""
        M = modality.navigation_map.num_resolutions
        R = self.num_runs
        tiles = next_phi[..., :M].reshape(R, -1)  # [R, T * S * M]
        weight = valid.unsqueeze(-1).expand(*valid.shape, M).reshape(R, -1).to(torch.float64)
        value = reward.reshape(*reward.shape[:2], 1, 1).to(torch.float64)  # [R, T, 1, 1]
        value = value.expand(*valid.shape, M).reshape(R, -1) * weight
        getattr(self, f"reward_sum_{modality.name}").scatter_add_(1, tiles, value)
        getattr(self, f"reward_count_{modality.name}").scatter_add_(1, tiles, weight)

    def weight_bytes(self) -> int:
        """Bytes of OVF weights held for all runs (a sparse pool's spare room included)."""
        return sum(w.weights.numel() * w.weights.element_size() for w in self.layers.values())

    def pooled_state_keys(self) -> list[str]:
        """State-dict keys of the sparse OVF pools, whose length is the rows stored (any)."""
        return [f"layers.{name}.weights" for name, layer in self.layers.items()
                if layer.storage == "sparse"]

    def stored_bytes(self) -> torch.Tensor:
        """Bytes of OVF weights and row tables each run holds in use, [R] int64.

        Dense layers count every weight; sparse ones the rows written so far (and the zero
        row); the row table of each layer adds 8 bytes a feature.
        """
        return sum(layer.stored_bytes() + 8 * layer.num_features
                   for layer in self.layers.values())

    def bytes_touched_per_agent_step(self) -> int:
        """Bytes of weights one TD update reads and writes per agent-step (all streams)."""
        return sum(
            self.layers[m.name].bytes_touched_per_transition() * m.num_streams
            for m in self.modalities
        )


#: Values of ``ovf_storage``: the OVF layers' storage (:data:`~neorl_torch.agent.ovf.STORAGES`)
#: or ``"auto"``.
OVF_STORAGES = ("auto", "dense", "sparse")


def ovf_storage_for(ovf_storage: str) -> str:
    """The OVF layers' storage: ``ovf_storage``, with ``"auto"`` decided.

    ``"auto"`` is the faster layout, which is dense for every agent measured so far: sparse
    storage halves the recommended agent's memory (its position x velocity tiles are half
    unvisited after 30 game minutes) but runs it at 0.43-0.81x the agent-steps per CPU second
    (docs/design.md, "OVF storage"); ``ovf_storage: sparse`` asks for it.
    """
    return "dense" if ovf_storage == "auto" else ovf_storage


def _check_resolution_weights(
    weights: Sequence[float] | None, modalities: Sequence[Modality]
) -> torch.Tensor | None:
    """The resolution weights as a float32 tensor [M], checked against every modality."""
    if weights is None:
        return None
    values = list(weights)
    if not values or not all(
        isinstance(w, (int, float)) and not isinstance(w, bool) and 0 <= w < float("inf")
        for w in values
    ):
        raise ValueError(
            f"resolution_weights must be numbers >= 0, one per resolution, got {values!r}"
        )
    for m in modalities:
        if m.navigation_map.num_resolutions != len(values):
            raise ValueError(
                f"resolution_weights has {len(values)} entries but modality {m.name!r} has "
                f"resolutions {list(m.navigation_map.resolutions)}: give one weight per resolution"
            )
    return torch.tensor(values, dtype=torch.float32)


def _check_unit(name: str, value: float, low_open: bool = False) -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    ok = ok and (0 < value <= 1 if low_open else 0 <= value <= 1)
    if not ok:
        allowed = "(0, 1]" if low_open else "[0, 1]"
        raise ValueError(f"{name} must be a number in {allowed}, got {name}={value!r}")
