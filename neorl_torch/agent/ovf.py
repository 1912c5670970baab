"""Orthogonal value functions (OVFs): one sparse linear layer per modality, for R runs at once.

For every tile k of a modality's navigation map (all resolutions, K tiles in all) there is one
OVF ``Q_k(x, a)``: how good action ``a`` is, from point ``x``, for making tile k active. With the
active features ``phi(x)`` of the stream (one per resolution and feature map),

    Q_k(x, a) = sum over f in phi(x) that OVF k reads of W[k, a, f].

Which features an OVF reads is the *coupling*, a block mask over (OVF resolution, feature block):

- ``"per-map"``: the OVFs of resolution N read only the features of resolution N (of every
  feature map), so each resolution is a tabular learner, as in the paper's multi-resolution agent;
- ``"all-maps"``: every OVF reads every active feature (tile coding).

Storage: ``weights [R, P]``, one row per run, and a row table ``rows [R, F]``. The weights of
feature f (in block j: one resolution of one feature map) are one *feature row* ``[A, width_j]``
(actions, OVFs ``k0_j .. k0_j + width_j``) starting at ``weights[r, rows[r, f]]``. A lookup for
one point reads one feature row per active feature; a TD update adds into one action's
``[width_j]`` of it per active feature. Nothing dense in the number of features is ever built.
Two layouts (``storage``):

- ``"dense"``: every feature row held from the start, block after block (block j's rows as
  ``[F_j, A, width_j]`` at ``offset_j``); ``rows`` is fixed;
- ``"sparse"``: a run holds only the rows it has written. ``weights[r, :Z]`` is the *zero row*
  (Z the longest feature row), never written, where every feature not yet stored points
  (``rows == UNSTORED``, 0), so it reads the initial value 0 exactly as a dense row would; the
  first TD update that writes feature f appends its row (zeros) to the run's pool and points
  ``rows[r, f]`` at it. The rows an update call writes are appended in feature order. The pool
  grows (for all runs at once) when a run needs more room.

Both hold the same values at every step, so values, TD errors and actions are the same to the
bit; the sparse layout holds less where many features are never visited (position x velocity
tiles: about half of the recommended agent's dense bytes after 30 game minutes), the dense one
skips the bookkeeping.

Learning is closed-form off-policy Q-learning (semi-gradient), no autograd (docs/design.md, "TD
learning of the OVFs").
Two implementations compute the same thing (:mod:`neorl_torch.compiled` picks one): plain torch
tensor code, the readable reference, and its compiled twin, fused numba kernels
(:mod:`neorl_torch.agent._ovf_kernels`, the default on the CPU where numba is installed), which
the tests hold to the reference. ``layer.backend`` names the one a layer runs (``"torch"`` or
``"numba"``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from neorl_torch.compiled import from_alias, note_fallback, resolve
from neorl_torch.nres.tile_map import MultiResolutionMap

COUPLINGS = ("per-map", "all-maps")
#: Step sizes of the TD update: ``"constant"`` (alpha) or ``"count"`` (``max(alpha, 1 / n)`` at a
#: (feature, action) row's n-th update: sample averages while a row is new, then alpha).
STEP_SIZES = ("constant", "count")
#: Layouts of the weights: every feature row held (``"dense"``) or the rows written so far only
#: (``"sparse"``); see the module docstring.
STORAGES = ("dense", "sparse")
#: ``rows[r, f]`` of a feature run r has not written (sparse storage): the zero row at 0.
UNSTORED = 0
#: Growth factor of the sparse pool when a run needs more room (amortised copies).
POOL_GROWTH = 1.25
#: The deprecated ``backend`` names and the implementation each means (None: the default).
BACKENDS = ("auto", "numba", "torch")
BACKEND_IMPLEMENTATIONS = {"auto": None, "numba": "compiled", "torch": "reference"}


def check_numba_backend(backend: str | None, device: torch.device) -> None:
    """Raise for ``backend="numba"`` (the kernels, no fallback) where they cannot run."""
    if backend == "numba" and not numba_available():
        raise ValueError("backend='numba' needs numba: pip install numba")
    if backend == "numba" and device.type != "cpu":
        raise ValueError(
            f"backend='numba' runs on the CPU; device={str(device)!r} needs backend='torch'"
        )


def ovf_backend(implementation: str | None, device: torch.device) -> str:
    """``"numba"`` or ``"torch"``: the OVF kernels an implementation gets on ``device``.

    The compiled twin needs numba and the CPU; elsewhere the torch reference runs, and
    :func:`~neorl_torch.compiled.note_fallback` says why.
    """
    if resolve(implementation) == "reference":
        return "torch"
    if not numba_available():
        note_fallback("OVF layer", "numba is not installed")
        return "torch"
    if device.type != "cpu":
        note_fallback("OVF layer", f"its weights are on {device}, the numba kernels run on the CPU")
        return "torch"
    return "numba"


def check_device(device: str | torch.device) -> torch.device:
    """A torch device, checked: ``"cpu"``, or a CUDA device that torch can see."""
    try:
        value = torch.device(device)
    except (RuntimeError, TypeError):
        raise ValueError(f"device must be 'cpu' or a CUDA device like 'cuda', got {device!r}"
                         ) from None
    if value.type not in ("cpu", "cuda"):
        raise ValueError(f"device must be 'cpu' or a CUDA device like 'cuda', got {device!r}")
    if value.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device={device!r} asked for, but torch sees no CUDA GPU here")
    return value


def numba_available() -> bool:
    """Whether the fused kernels can be used (numba importable)."""
    try:
        import neorl_torch.agent._ovf_kernels  # noqa: F401
    except ImportError:
        return False
    return True


@dataclass(frozen=True)
class Block:
    """Feature block j of the stream's feature space.

    It holds features ``[f0, f0 + size)``, read by OVFs ``[k0, k0 + width)``; its weights
    ``[size, A, width]`` start at ``offset`` of a run's row.
    """

    f0: int
    size: int
    k0: int
    width: int
    offset: int


class OVFLayer(nn.Module):
    """The OVFs of one modality for R independent runs, as one block-sparse linear layer.

    Args:
        target_map (MultiResolutionMap): the navigation map; its K tiles are the OVFs' targets,
            and its features are the first blocks of the stream's features.
        extra_maps (sequence of MultiResolutionMap): further feature maps of the stream (for
            example a velocity map), appended after the navigation map's features.
        coupling (str): ``"per-map"`` or ``"all-maps"``.
        num_runs (int): R, independent agents; each has its own weights.
        num_actions (int): A.
        backend (str, optional): deprecated alias of ``implementation``: ``"auto"`` (the
            default), ``"numba"`` (the compiled twin, an error where it cannot run) or
            ``"torch"`` (the reference).
        device (str or torch.device): where the weights live and the torch reference computes
            (``"cpu"``; a CUDA device runs the reference). Inputs may be on the CPU; the
            results come back to the CPU, where the env and the features are.
        step_size (str): ``"constant"`` or ``"count"`` (:data:`STEP_SIZES`).
        implementation (str, optional): ``"compiled"`` (numba kernels on the CPU, the torch
            reference elsewhere, said once) or ``"reference"``; None: the process default
            (:mod:`neorl_torch.compiled`).
        storage (str): ``"dense"`` (every feature row held) or ``"sparse"`` (the rows a run
            has written; :data:`STORAGES`, the module docstring).

    A stream's active features ``phi`` are a LongTensor ``[..., n]``, n the number of resolutions
    summed over the maps; entry j is the active feature of block j in the stream's feature space
    (each map's ``MultiResolutionMap.indices`` plus the map's offset, see ``map_offsets``).

    Examples:
        >>> from neorl_torch.nres import MultiResolutionMap
        >>> layer = OVFLayer(MultiResolutionMap((2, 3), 0.0, 1.0), num_runs=2)
        >>> phi = layer.target_map.indices(torch.rand(2, 1, 2))
        >>> layer.values(phi).shape
        torch.Size([2, 1, 4, 13])
    """

    def __init__(
        self,
        target_map: MultiResolutionMap,
        extra_maps: Sequence[MultiResolutionMap] = (),
        coupling: str = "per-map",
        num_runs: int = 1,
        num_actions: int = 4,
        backend: str | None = None,
        device: str | torch.device = "cpu",
        step_size: str = "constant",
        implementation: str | None = None,
        storage: str = "dense",
    ) -> None:
        super().__init__()
        device = check_device(device)
        if storage not in STORAGES:
            raise ValueError(f"storage must be one of {STORAGES}, got storage={storage!r}")
        self.storage = storage
        if step_size not in STEP_SIZES:
            raise ValueError(f"step_size must be one of {STEP_SIZES}, got step_size={step_size!r}")
        self.step_size = step_size
        if coupling not in COUPLINGS:
            raise ValueError(f"coupling must be one of {COUPLINGS}, got coupling={coupling!r}")
        for name, value in (("num_runs", num_runs), ("num_actions", num_actions)):
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {name}={value!r}")
        implementation = from_alias(implementation, "backend", backend, BACKEND_IMPLEMENTATIONS)
        check_numba_backend(backend, device)
        self.backend = ovf_backend(implementation, device)
        M = target_map.num_resolutions
        if coupling == "per-map":
            for m in extra_maps:
                if m.num_resolutions != M:
                    raise ValueError(
                        f"coupling='per-map' pairs resolution i of every feature map with "
                        f"resolution i of the navigation map, so every map needs {M} "
                        f"resolutions; got a map with resolutions={m.resolutions}"
                    )
        self.coupling = coupling
        self.num_runs, self.num_actions = num_runs, num_actions
        self.target_map = target_map
        self.num_ovfs = K = target_map.num_features
        k0s = target_map.offsets.tolist()

        blocks, map_offsets = [], []
        f_start, offset = 0, 0
        for m in (target_map, *extra_maps):
            map_offsets.append(f_start)
            for i in range(m.num_resolutions):
                size = int(m.sizes[i])
                k0, width = (k0s[i], int(target_map.sizes[i])) if coupling == "per-map" else (0, K)
                blocks.append(Block(f_start + int(m.offsets[i]), size, k0, width, offset))
                offset += size * num_actions * width
            f_start += m.num_features
        self.blocks = tuple(blocks)
        self.map_offsets = tuple(map_offsets)
        self.num_features = f_start
        self.num_slots = len(blocks)

        reads = torch.zeros(K, dtype=torch.float32)
        readers: list[list[int]] = [[] for _ in range(K)]
        for j, b in enumerate(blocks):
            reads[b.k0 : b.k0 + b.width] += 1
            for k in range(b.k0, b.k0 + b.width):
                readers[k].append(j)
        L = max(len(r) for r in readers)
        tile_blocks = torch.full((K, L), -1, dtype=torch.long)
        for k, r in enumerate(readers):
            tile_blocks[k, : len(r)] = torch.tensor(r)
        self._overlapping = bool((reads > 1).any())
        #: How many active features each OVF reads (n_k in alpha / n_k).
        self.register_buffer("reads_per_ovf", reads, persistent=False)
        self._tables = {
            "f0": np.array([b.f0 for b in blocks], dtype=np.int64),
            "width": np.array([b.width for b in blocks], dtype=np.int64),
            "k0": np.array([b.k0 for b in blocks], dtype=np.int64),
            "offset": np.array([b.offset for b in blocks], dtype=np.int64),
            "inv_reads": (1.0 / reads).numpy(),
            "tile_blocks": tile_blocks.numpy(),
        }
        self.register_buffer("_tile_blocks", tile_blocks, persistent=False)
        # Active feature j of a point must lie in block j: [f0_j, f0_j + F_j). Checked before
        # any kernel reads or writes weights at it (an index outside would touch another
        # block's weights, or memory the layer does not own).
        self._feature_low = torch.tensor([b.f0 for b in blocks], dtype=torch.long)
        self._feature_high = torch.tensor([b.f0 + b.size for b in blocks], dtype=torch.long)
        # Where each feature's row [A, width_j] starts in the dense layout, and its length.
        dense_rows = self._dense_rows()
        self.register_buffer("row_length", torch.cat(
            [torch.full((b.size,), num_actions * b.width) for b in blocks]), persistent=False)
        if storage == "dense":
            self.register_buffer("weights", torch.zeros(num_runs, offset, dtype=torch.float32))
            # The same table for every run: a stride-0 view keeps one copy in the cache.
            self.register_buffer("rows", dense_rows.expand(num_runs, -1), persistent=False)
        else:
            self.zero_row_length = int(self.row_length.max())
            self.register_buffer(
                "weights", torch.zeros(num_runs, self.zero_row_length, dtype=torch.float32))
            self.register_buffer("rows", torch.full((num_runs, f_start), UNSTORED,
                                                    dtype=torch.long))
        # How much of each run's weights is in use (sparse: the zero row and the stored rows).
        self.register_buffer("used", torch.full((num_runs,), self.weights.shape[1],
                                                dtype=torch.long), persistent=False)
        if step_size == "count":
            # Updates so far of each (feature, action) row, for the count-based step size.
            self.register_buffer(
                "update_counts", torch.zeros(num_runs, f_start * num_actions, dtype=torch.float32)
            )
        self.to(device)

    @property
    def device(self) -> torch.device:
        """Where the weights are."""
        return self.weights.device

    # ------------------------------------------------------------------ storage
    def block_weights(self, j: int) -> torch.Tensor:
        """Weights of feature block j, a view [R, F_j, A, width_j] (dense storage only)."""
        if self.storage != "dense":
            raise ValueError(
                "block_weights views the dense layout; storage='sparse' holds feature rows in "
                "a pool (read them with dense_weights() or values())"
            )
        b = self.blocks[j]
        region = self.weights[:, b.offset : b.offset + b.size * self.num_actions * b.width]
        return region.view(self.num_runs, b.size, self.num_actions, b.width)

    def num_parameters(self) -> int:
        """Weights per run of the dense layout (every feature row)."""
        return sum(b.size * self.num_actions * b.width for b in self.blocks)

    def bytes_touched_per_transition(self) -> int:
        """Bytes of weights one TD update reads and writes per stream transition.

        It reads every OVF's values of all actions at ``x'`` (for the max) and reads and writes
        every OVF's value of the taken action at ``x``: one row per active feature.
        """
        per_action = sum(b.width for b in self.blocks)
        return self.weights.element_size() * per_action * (self.num_actions + 2)

    def stored_bytes(self) -> torch.Tensor:
        """Bytes of weights each run holds in use, [R] int64 (sparse: zero row and rows written).

        The row table adds ``8 * num_features`` bytes a run; the pool's spare room
        (``weights.shape[1] - used``) is not counted.
        """
        return self.used.cpu() * self.weights.element_size()

    def _read_rows(self, runs: torch.Tensor, features: torch.Tensor, b: Block,
                   actions: torch.Tensor | None = None) -> torch.Tensor:
        """Feature rows of block b: [..., A, width] at ``features`` [...] of ``runs`` [...].

        With ``actions`` [...], only those actions' rows: [..., width].
        """
        base = self.rows[runs, features]
        if actions is None:
            columns = torch.arange(self.num_actions * b.width, device=self.device)
            flat = self.weights[runs.unsqueeze(-1), base.unsqueeze(-1) + columns]
            return flat.view(*base.shape, self.num_actions, b.width)
        return self.weights[runs.unsqueeze(-1), self._action_row(base, actions, b)]

    def _action_row(self, base: torch.Tensor, actions: torch.Tensor, b: Block) -> torch.Tensor:
        """Indices [..., width] of the weights of action ``actions`` in the rows at ``base``."""
        columns = torch.arange(b.width, device=self.device)
        return (base + actions * b.width).unsqueeze(-1) + columns

    def dense_weights(self) -> torch.Tensor:
        """The layer as a dense tensor W [R, K, A, F] (zeros where the coupling masks).

        For tests.
        """
        R, A = self.num_runs, self.num_actions
        dense = torch.zeros(R, self.num_ovfs, A, self.num_features, dtype=self.weights.dtype,
                            device=self.device)
        runs = torch.arange(R, device=self.device).view(R, 1)
        for b in self.blocks:
            features = torch.arange(b.f0, b.f0 + b.size, device=self.device).expand(R, -1)
            block = self._read_rows(runs.expand(R, b.size), features, b)  # [R, F_j, A, width]
            dense[:, b.k0 : b.k0 + b.width, :, b.f0 : b.f0 + b.size] += block.permute(0, 3, 2, 1)
        return dense.cpu()

    def _store_rows(self, phi: torch.Tensor, valid: torch.Tensor) -> None:
        """Sparse storage: give every feature a TD update will write a row (zeros), if it has none.

        Args:
            phi (LongTensor, [R, T, S, n]): active features at x of the update's transitions.
            valid (BoolTensor, [R, T, S]): the transitions learned from (only theirs are written).

        A run's new rows are appended to its pool in feature order; the pool grows first where a
        run needs more room.
        """
        R = self.num_runs
        if self.backend == "numba":
            from neorl_torch.agent import _ovf_kernels

            need = np.zeros(R, dtype=np.int64)
            phi_np, valid_np = phi.contiguous().numpy(), valid.contiguous().numpy()
            while True:
                _ovf_kernels.store_rows(
                    self.rows.numpy(), self.used.numpy(), phi_np, valid_np,
                    self.row_length.numpy(), self.weights.shape[1], need,
                )
                if int(need.max()) <= self.weights.shape[1]:
                    return
                self._reserve(int(need.max()))
        written = torch.zeros(R, self.num_features, dtype=torch.long, device=self.device)
        written.scatter_add_(1, phi.reshape(R, -1),
                             valid.unsqueeze(-1).expand(phi.shape).reshape(R, -1).long())
        new = (written > 0) & (self.rows == UNSTORED)
        length = self.row_length * new  # [R, F]
        end = self.used.unsqueeze(1) + length.cumsum(dim=1)
        self._reserve(int(end[:, -1].max()))
        self.rows = torch.where(new, end - length, self.rows)
        self.used = end[:, -1].clone()

    def _reserve(self, size: int) -> None:
        """Sparse storage: make the pool hold at least ``size`` weights a run.

        It grows by :data:`POOL_GROWTH` at least, in whole 4 KiB pages, for all runs at once.
        """
        held = self.weights.shape[1]
        if size <= held:
            return
        size = max(size, int(held * POOL_GROWTH))
        size = -(-size // 1024) * 1024
        grown = torch.zeros(self.num_runs, size, dtype=self.weights.dtype, device=self.device)
        grown[:, :held] = self.weights
        self.weights = grown

    def _load_from_state_dict(self, state_dict, prefix, local_metadata, strict, missing_keys,
                              unexpected_keys, error_msgs) -> None:
        """Load either layout into this one (older files and checkpoints hold dense weights).

        A sparse state (``weights`` [R, L] with ``rows`` [R, F]) is checked (every row inside
        the pool, the zero row zero) before use; its pool may have any length.
        """
        weights, rows = state_dict.get(prefix + "weights"), state_dict.get(prefix + "rows")
        if torch.is_tensor(weights) and weights.dim() == 2 and weights.shape[0] == self.num_runs:
            if rows is not None:
                self._check_sparse_state(weights, rows)
            if self.storage == "sparse":
                if rows is None and weights.shape[1] == self.num_parameters():
                    weights, rows = self._sparse_from_dense(weights)
                if rows is not None:
                    state_dict[prefix + "rows"] = rows
                    self.weights = torch.zeros_like(weights, device=self.device)
                    self.used = self._used_of(rows)
            elif rows is not None:
                weights = self._dense_from_sparse(weights, rows)
                del state_dict[prefix + "rows"]
            state_dict[prefix + "weights"] = weights
        super()._load_from_state_dict(state_dict, prefix, local_metadata, strict, missing_keys,
                                      unexpected_keys, error_msgs)

    def _check_sparse_state(self, weights: torch.Tensor, rows: torch.Tensor) -> None:
        """Raise ValueError unless ``rows`` [R, F] points inside the pool ``weights`` [R, L]."""
        R, F = self.num_runs, self.num_features
        if not torch.is_tensor(rows) or rows.dtype not in (torch.int32, torch.int64) \
                or tuple(rows.shape) != (R, F):
            raise ValueError(
                f"the sparse OVF state's rows must be an integer tensor [R={R}, F={F}], got "
                f"{getattr(rows, 'dtype', type(rows).__name__)} "
                f"{list(getattr(rows, 'shape', ()))}"
            )
        rows = rows.long().cpu()
        zero = int(self.row_length.max())
        end = rows + self.row_length.cpu()
        bad = (rows != UNSTORED) & ((rows < zero) | (end > weights.shape[1]))
        if bool(bad.any()):
            r, f = bad.nonzero()[0].tolist()
            raise ValueError(
                f"the sparse OVF state's rows[{r}, {f}] = {int(rows[r, f])} points outside its "
                f"pool of {weights.shape[1]} weights (stored rows lie in {zero}.."
                f"{weights.shape[1] - int(self.row_length[f])})"
            )
        if weights.shape[1] < zero or bool((weights[:, :zero] != 0).any()):
            raise ValueError(
                f"the sparse OVF state's pool must start with {zero} zeros (the zero row of "
                f"unstored features), got a pool of {weights.shape[1]} weights that does not"
            )

    def _used_of(self, rows: torch.Tensor) -> torch.Tensor:
        """Weights in use per run [R]: the zero row and the end of the last stored row."""
        zero = int(self.row_length.max())
        end = (rows.long().cpu() + self.row_length.cpu()) * (rows.cpu() != UNSTORED)
        return end.amax(dim=1).clamp_min(zero).to(self.device)

    def _dense_rows(self) -> torch.Tensor:
        """Where each feature's row starts in the dense layout, [F]."""
        return torch.cat([b.offset + torch.arange(b.size) * self.num_actions * b.width
                          for b in self.blocks])

    def _sparse_from_dense(self, dense: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A dense state [R, P] as a sparse one: the rows holding a non-zero, in feature order."""
        dense = dense.cpu()
        zero = int(self.row_length.max())
        starts, lengths = self._dense_rows(), self.row_length.cpu()
        held = torch.cat([  # [R, F]: whether feature f's row holds a non-zero weight
            dense[:, b.offset : b.offset + b.size * self.num_actions * b.width]
            .view(self.num_runs, b.size, -1).ne(0).any(dim=-1) for b in self.blocks
        ], dim=1)
        length = lengths * held
        end = zero + length.cumsum(dim=1)
        rows = torch.where(held, end - length, UNSTORED)
        weights = torch.zeros(self.num_runs, int(end[:, -1].max()), dtype=dense.dtype)
        for r, f in held.nonzero().tolist():
            at, start, n = int(rows[r, f]), int(starts[f]), int(lengths[f])
            weights[r, at : at + n] = dense[r, start : start + n]
        return weights, rows

    def _dense_from_sparse(self, weights: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        """A sparse state (pool [R, L], rows [R, F]) in the dense layout [R, P]."""
        weights, rows = weights.cpu(), rows.long().cpu()
        dense = torch.zeros(self.num_runs, self.num_parameters(), dtype=weights.dtype)
        starts, lengths = self._dense_rows().tolist(), self.row_length.cpu().tolist()
        for r, f in (rows != UNSTORED).nonzero().tolist():
            start, length, at = starts[f], lengths[f], int(rows[r, f])
            dense[r, start : start + length] = weights[r, at : at + length]
        return dense

    def _check(self, phi: torch.Tensor, name: str, dims: int) -> None:
        if (
            not torch.is_tensor(phi)
            or phi.dtype != torch.long
            or phi.dim() != dims
            or phi.shape[0] != self.num_runs
            or phi.shape[-1] != self.num_slots
        ):
            raise ValueError(
                f"{name} must be a LongTensor of {dims} dims [R={self.num_runs}, ..., "
                f"n={self.num_slots}] of active features, got "
                f"{getattr(phi, 'dtype', type(phi).__name__)} shape "
                f"{tuple(getattr(phi, 'shape', ()))}"
            )

    def _check_features(self, phi: torch.Tensor, name: str) -> None:
        """Raise ``ValueError`` unless every active feature lies in its slot's block."""
        bad = (phi < self._feature_low) | (phi >= self._feature_high)
        if bool(bad.any()):
            where = tuple(bad.nonzero()[0].tolist())
            j = where[-1]
            raise ValueError(
                f"{name} holds feature {int(phi[where])} at index {list(where)}; slot {j} "
                f"allows features {int(self._feature_low[j])}..{int(self._feature_high[j]) - 1} "
                f"(block {j} of the layer's maps)"
            )

    def _check_index(self, values: torch.Tensor, name: str, size: int, what: str) -> None:
        """Raise ``ValueError`` unless ``values`` is a LongTensor of indices in 0..size-1."""
        if not torch.is_tensor(values) or values.dtype != torch.long:
            raise ValueError(
                f"{name} must be a LongTensor of {what} in 0..{size - 1}, got "
                f"{getattr(values, 'dtype', type(values).__name__)}"
            )
        bad = (values < 0) | (values >= size)
        if bool(bad.any()):
            where = tuple(bad.nonzero()[0].tolist())
            raise ValueError(
                f"{name} must be {what} in 0..{size - 1}, got {int(values[where])} at index "
                f"{list(where)}"
            )

    # ------------------------------------------------------------------ lookup
    def values(self, phi: torch.Tensor) -> torch.Tensor:
        """All OVFs' action values at the given points (for value maps and tests).

        Args:
            phi (LongTensor, [R, Q, n]): active features of Q points per run.

        Returns:
            Tensor, [R, Q, A, K]: ``Q_k(x, a)``.
        """
        self._check(phi, "phi", 3)
        self._check_features(phi, "phi")
        phi = phi.to(self.device)
        R, Q = phi.shape[:2]
        runs = torch.arange(R, device=self.device).view(R, 1).expand(R, Q)
        q = torch.zeros(R, Q, self.num_actions, self.num_ovfs, dtype=self.weights.dtype,
                        device=self.device)
        for j, b in enumerate(self.blocks):
            q[..., b.k0 : b.k0 + b.width] += self._read_rows(runs, phi[..., j], b)
        return q

    def values_of_run(self, run: int, phi: torch.Tensor) -> torch.Tensor:
        """All OVFs' action values of one run at many points (for value maps).

        Args:
            run (int): which run's weights.
            phi (LongTensor, [Q, n]): active features of Q points.

        Returns:
            Tensor, [Q, A, K].
        """
        if phi.dim() != 2 or phi.shape[-1] != self.num_slots or phi.dtype != torch.long:
            raise ValueError(
                f"phi must be a LongTensor [Q, n={self.num_slots}], got {phi.dtype} "
                f"shape {tuple(phi.shape)}"
            )
        if not 0 <= run < self.num_runs:
            raise ValueError(f"run must be in 0..{self.num_runs - 1}, got run={run!r}")
        self._check_features(phi, "phi")
        phi = phi.to(self.device)
        q = torch.zeros(phi.shape[0], self.num_actions, self.num_ovfs, dtype=self.weights.dtype,
                        device=self.device)
        runs = torch.full(phi.shape[:1], run, device=self.device)
        for j, b in enumerate(self.blocks):
            q[..., b.k0 : b.k0 + b.width] += self._read_rows(runs, phi[:, j], b)
        return q.cpu()

    def action_values(
        self, phi: torch.Tensor, tiles: torch.Tensor, desire: torch.Tensor
    ) -> torch.Tensor:
        """Desire-weighted sum of OVFs: ``sum over streams and entries of desire * Q_tile(x, a)``.

        Only entries with non-zero desire are evaluated (numba backend).

        Args:
            phi (LongTensor, [R, S, n]): active features of each stream's point.
            tiles (LongTensor, [R, S, D]): tiles with desire (repeats add up).
            desire (Tensor, [R, S, D]): the desire of each entry.

        Returns:
            Tensor, [R, A] float32.
        """
        self._check(phi, "phi", 3)
        if tiles.shape[:2] != phi.shape[:2] or desire.shape != tiles.shape:
            raise ValueError(
                f"tiles and desire must both be [R, S, D] with phi's [R, S] = "
                f"{tuple(phi.shape[:2])}, got tiles {tuple(tiles.shape)} and desire "
                f"{tuple(desire.shape)}"
            )
        self._check_features(phi, "phi")
        self._check_index(tiles, "tiles", self.num_ovfs, "OVF indices (tiles)")
        if self.backend == "numba":
            from neorl_torch.agent import _ovf_kernels

            out = torch.empty(self.num_runs, self.num_actions, dtype=torch.float32)
            t = self._tables
            _ovf_kernels.desire_weighted_values(
                self.weights.numpy(), self.rows.numpy(), phi.contiguous().numpy(),
                tiles.contiguous().numpy(), desire.to(torch.float32).contiguous().numpy(),
                t["width"], t["k0"], t["tile_blocks"], self.num_actions, out.numpy(),
            )
            return out
        R, S, D = tiles.shape
        runs = torch.arange(R, device=self.device).view(R, 1, 1).expand(R, S, D)
        q = self.values_at(runs, phi.to(self.device), tiles.to(self.device))  # [R, S, D, A]
        return torch.einsum("rsda,rsd->ra", q, desire.to(self.device, q.dtype)).cpu()

    def values_at(self, runs: torch.Tensor, phi: torch.Tensor, tiles: torch.Tensor
                  ) -> torch.Tensor:
        """Q [N, S, D, A] of the OVFs ``tiles`` [N, S, D] at points phi [N, S, n] (torch).

        Only the OVFs asked for are read; ``runs`` [N, S, D] says whose weights each entry reads.
        """
        q = torch.zeros(*tiles.shape, self.num_actions, dtype=self.weights.dtype,
                        device=self.device)
        actions = torch.arange(self.num_actions, device=self.device)
        for j, b in enumerate(self.blocks):
            local = tiles - b.k0
            inside = (local >= 0) & (local < b.width)
            base = self.rows[runs, phi[..., j].unsqueeze(-1).expand(tiles.shape)]
            at = (base + local.clamp(0, b.width - 1)).unsqueeze(-1) + actions * b.width
            q += self.weights[runs.unsqueeze(-1), at] * inside.unsqueeze(-1)
        return q

    # ------------------------------------------------------------------ learning
    @torch.no_grad()
    def td_update(
        self,
        phi: torch.Tensor,
        actions: torch.Tensor,
        next_phi: torch.Tensor,
        valid: torch.Tensor,
        alpha: float,
        gamma: float,
    ) -> torch.Tensor:
        """Q-learning of every OVF from T consecutive transitions per run and stream, in order.

        For each step t: ``c_k = 1`` if ``x'`` lies in tile k (then the OVF terminates);
        ``delta_k = c_k + gamma (1 - c_k) max_b Q_k(x', b) - Q_k(x, a)``;
        ``W[k, a, f] += alpha / n_k * delta_k`` for each of the n_k active features OVF k reads.
        All streams of a run learn from the weights as they were before step t, and their
        increments add up; step t + 1 sees the result of step t.

        Args:
            phi (LongTensor, [R, T, S, n]): active features at ``x``.
            actions (LongTensor, [R, T]): action taken in each run (shared by its streams).
            next_phi (LongTensor, [R, T, S, n]): active features at ``x'``; its first M entries
                (the navigation map's) are the tiles ``x'`` lies in.
            valid (BoolTensor, [R, T, S]): transitions to learn from (False across a reset).
            alpha (float): step size.
            gamma (float): discount.

        Returns:
            Tensor, [R] float64: mean |delta| over the last step's valid transitions and all
            OVFs (nan if none); one step per call keeps the statistic cheap.
        """
        self._check(phi, "phi", 4)
        self._check(next_phi, "next_phi", 4)
        R, T, S = phi.shape[:3]
        if next_phi.shape != phi.shape or actions.shape != (R, T) or valid.shape != (R, T, S):
            raise ValueError(
                f"td_update needs phi and next_phi [R, T, S, n], actions [R, T], valid "
                f"[R, T, S]; got {tuple(phi.shape)}, {tuple(next_phi.shape)}, "
                f"{tuple(actions.shape)}, {tuple(valid.shape)}"
            )
        if T == 0:
            raise ValueError("td_update needs at least one step (T >= 1), got an empty batch")
        self._check_index(actions, "actions", self.num_actions, "actions")
        self._check_features(phi, "phi")
        self._check_features(next_phi, "next_phi")
        if valid.dtype != torch.bool:
            raise ValueError(f"valid must be a BoolTensor [R, T, S], got {valid.dtype}")
        error = torch.zeros(R, dtype=torch.float64)
        if self.storage == "sparse":
            self._store_rows(phi.to(self.device), valid.to(self.device))
        if self.backend == "numba":
            from neorl_torch.agent import _ovf_kernels

            t = self._tables
            count_step = self.step_size == "count"
            counts = self.update_counts.numpy() if count_step \
                else np.zeros((R, 1), dtype=np.float32)
            _ovf_kernels.td_batch(
                self.weights.numpy(), self.rows.numpy(), phi.contiguous().numpy(),
                actions.contiguous().numpy(), next_phi.contiguous().numpy(),
                valid.contiguous().numpy(), np.float32(alpha), np.float32(gamma), t["width"],
                t["k0"], t["inv_reads"],
                self.num_actions, self.num_ovfs, self.target_map.num_resolutions,
                self._overlapping, error.numpy(), counts, count_step,
            )
        else:
            d = self.device
            phi, actions, next_phi, valid = (x.to(d) for x in (phi, actions, next_phi, valid))
            for step in range(T):
                step_error = self._td_step(
                    phi[:, step], actions[:, step], next_phi[:, step], valid[:, step], alpha, gamma
                )
            error = step_error.cpu()
            valid = valid.cpu()
        count = valid[:, -1].sum(dim=1).to(torch.float64) * self.num_ovfs
        return error / count

    def _td_step(
        self,
        phi: torch.Tensor,
        actions: torch.Tensor,
        next_phi: torch.Tensor,
        valid: torch.Tensor,
        alpha: float,
        gamma: float,
    ) -> torch.Tensor:
        """One step of :meth:`td_update` in torch; returns the sum of |delta| per run [R]."""
        R, S = phi.shape[:2]
        M = self.target_map.num_resolutions
        runs = torch.arange(R, device=self.device).view(R, 1).expand(R, S)
        act = actions.view(R, 1).expand(R, S)
        q_next = self.values(next_phi)  # [R, S, A, K]
        target = gamma * q_next.amax(dim=2)
        target.scatter_(-1, next_phi[..., :M], 1.0)
        q_now = torch.zeros_like(target)
        for j, b in enumerate(self.blocks):
            q_now[..., b.k0 : b.k0 + b.width] += self._read_rows(runs, phi[..., j], b, act)
        delta = (target - q_now) * valid.unsqueeze(-1)
        if self.step_size == "count":
            return self._count_step(phi, act, delta, valid, alpha)
        step = alpha * (1.0 / self.reads_per_ovf) * delta
        for j, b in enumerate(self.blocks):
            at = self._action_row(self.rows[runs, phi[..., j]], act, b)  # [R, S, width]
            self.weights.index_put_(
                (runs.unsqueeze(-1).expand_as(at), at), step[..., b.k0 : b.k0 + b.width],
                accumulate=True,
            )
        return delta.abs().sum(dim=(1, 2)).to(torch.float64)

    def _count_step(
        self, phi: torch.Tensor, act: torch.Tensor, delta: torch.Tensor, valid: torch.Tensor,
        alpha: float,
    ) -> torch.Tensor:
        """The update of :meth:`_td_step` with count-based step sizes, stream by stream.

        A (feature, action) row's n-th update steps by ``max(alpha, 1 / n)``; the streams of a
        step are counted in order, as the kernel counts them.
        """
        R, S = phi.shape[:2]
        runs = torch.arange(R, device=phi.device)
        counts = self.update_counts
        scaled = delta / self.reads_per_ovf
        for s in range(S):
            for j, b in enumerate(self.blocks):
                row = phi[:, s, j] * self.num_actions + act[:, s]  # [R]
                counts[runs, row] += valid[:, s].to(counts.dtype)
                step = torch.clamp(1.0 / counts[runs, row].clamp_min(1.0), min=alpha)  # [R]
                step = step * valid[:, s]
                at = self._action_row(self.rows[runs, phi[:, s, j]], act[:, s], b)  # [R, width]
                self.weights[runs.unsqueeze(-1), at] += (
                    step.unsqueeze(-1) * scaled[:, s, b.k0 : b.k0 + b.width]
                )
        return delta.abs().sum(dim=(1, 2)).to(torch.float64)
