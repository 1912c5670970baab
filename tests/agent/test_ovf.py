"""The sparse OVF layer against dense references, in both implementations, and learning the
discounted steps to every tile of a small deterministic world (docs/design.md, "TD learning of the
OVFs")."""

from __future__ import annotations

import re

import pytest
import torch
from ovf_helpers import BACKENDS, one_numba_thread  # noqa: F401 (an autouse fixture)

from neorl_torch.agent.ovf import OVFLayer, numba_available
from neorl_torch.nres.tile_map import MultiResolutionMap, TileMap

COUPLINGS = ["per-map", "all-maps"]
NAV_RESOLUTIONS = (2, 3, 5)
EXTRA_RESOLUTIONS = (2, 3, 4)  # a velocity-like map; per-map needs as many resolutions


# ---------------------------------------------------------------------------------------------
# Helpers: an independent dense picture of the layer
# ---------------------------------------------------------------------------------------------


def make_maps(extra: bool) -> tuple[MultiResolutionMap, tuple[MultiResolutionMap, ...]]:
    nav = MultiResolutionMap(NAV_RESOLUTIONS, 0.0, 1.0)
    extra_maps = (MultiResolutionMap(EXTRA_RESOLUTIONS, -5.0, 5.0),) if extra else ()
    return nav, extra_maps


def make_layer(coupling, backend, extra=False, num_runs=2, seed=0):
    """A layer with random weights in [0, 1) (so that every weight is non-zero)."""
    nav, extra_maps = make_maps(extra)
    layer = OVFLayer(nav, extra_maps, coupling=coupling, num_runs=num_runs, backend=backend)
    generator = torch.Generator().manual_seed(seed)
    layer.weights.copy_(torch.rand(layer.weights.shape, generator=generator))
    return layer


def random_phi(layer: OVFLayer, extra_maps, shape, generator) -> torch.Tensor:
    """Active features [*shape, n] of random points of every map of the layer."""
    parts, offset = [], 0
    for m in (layer.target_map, *extra_maps):
        u = torch.rand(*shape, 2, generator=generator, dtype=torch.float64)
        parts.append(m.indices(m.lo + u * (m.hi - m.lo)) + offset)
        offset += m.num_features
    return torch.cat(parts, dim=-1)


def one_hot(phi: torch.Tensor, num_features: int) -> torch.Tensor:
    """Dense float64 codes [..., F] of active features [..., n]."""
    return torch.zeros(*phi.shape[:-1], num_features, dtype=torch.float64).scatter_(-1, phi, 1.0)


def resolution_position(m: MultiResolutionMap) -> torch.Tensor:
    """For every feature of a map, the position of its resolution in the map's stack."""
    return torch.repeat_interleave(
        torch.arange(m.num_resolutions), torch.tensor([n * n for n in m.resolutions])
    )


def coupling_mask(nav, extra_maps, coupling) -> torch.Tensor:
    """BoolTensor [K, F]: which features OVF k reads, from the spec (not from the layer)."""
    ovf_res = resolution_position(nav)
    feature_res = torch.cat([resolution_position(m) for m in (nav, *extra_maps)])
    if coupling == "all-maps":
        return torch.ones(len(ovf_res), len(feature_res), dtype=torch.bool)
    return ovf_res[:, None] == feature_res[None, :]


def dense_values(dense: torch.Tensor, phi: torch.Tensor) -> torch.Tensor:
    """Q [R, Q, A, K] = one-hots [R, Q, F] times dense weights [R, K, A, F]."""
    return torch.einsum("rkaf,rqf->rqak", dense.double(), one_hot(phi, dense.shape[-1]))


def reference_td(dense, mask, phi, actions, next_phi, valid, alpha, gamma):
    """Dense Q-learning of every OVF, written from docs/design.md ("TD learning"), in float64.

    Per step: c_k = 1 if x' lies in tile k; delta_k = c_k + gamma (1 - c_k) max_b Q_k(x', b) -
    Q_k(x, a); W[k, a, f] += alpha / n_k delta_k for every active f that OVF k reads, n_k being how
    many active features OVF k reads. All streams of a step use the weights before the step.
    """
    W = dense.double().clone()  # [R, K, A, F]
    R, T = actions.shape
    K, F = W.shape[1], W.shape[3]
    mask = mask.double()
    runs = torch.arange(R)
    for t in range(T):
        x, x_next = one_hot(phi[:, t], F), one_hot(next_phi[:, t], F)  # [R, S, F]
        a = actions[:, t]
        q_now = torch.einsum("rkf,rsf->rsk", W[runs, :, a], x)
        q_next = torch.einsum("rkbf,rsf->rsbk", W, x_next).amax(dim=2)
        # x' lies in tile k: the navigation map's features come first, and are the tiles.
        reached = x_next[..., :K]
        target = reached + gamma * (1 - reached) * q_next
        delta = (target - q_now) * valid[:, t, :, None]
        n_k = torch.einsum("kf,rsf->rsk", mask, x)  # active features OVF k reads
        W[runs, :, a] += torch.einsum("rsk,kf,rsf->rkf", alpha * delta / n_k, mask, x)
    return W


# ---------------------------------------------------------------------------------------------
# Lookup: the sparse layer equals the dense computation
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("extra", [False, True], ids=["nav-only", "with-velocity-map"])
@pytest.mark.parametrize("coupling", COUPLINGS)
def test_dense_weights_follow_the_coupling_mask(coupling, extra):
    layer = make_layer(coupling, "torch", extra)
    nav, extra_maps = make_maps(extra)
    mask = coupling_mask(nav, extra_maps, coupling)  # [K, F]
    dense = layer.dense_weights()
    assert dense.shape == (2, nav.num_features, 4, mask.shape[1])
    # Every stored weight is non-zero, and appears exactly once in the dense picture.
    assert torch.equal(dense != 0, mask[None, :, None, :].expand_as(dense))
    assert int(mask.sum()) * 4 == layer.num_parameters()
    torch.testing.assert_close(dense.sum(dim=(1, 2, 3)), layer.weights.sum(dim=1))


@pytest.mark.parametrize("extra", [False, True], ids=["nav-only", "with-velocity-map"])
@pytest.mark.parametrize("coupling", COUPLINGS)
def test_n_k_is_the_number_of_feature_blocks_an_ovf_reads(coupling, extra):
    layer = make_layer(coupling, "torch", extra)
    maps = 2 if extra else 1
    expected = 1 * maps if coupling == "per-map" else len(NAV_RESOLUTIONS) * maps
    assert layer.reads_per_ovf.tolist() == [float(expected)] * layer.num_ovfs


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("extra", [False, True], ids=["nav-only", "with-velocity-map"])
@pytest.mark.parametrize("coupling", COUPLINGS)
def test_sparse_values_equal_one_hots_times_dense_weights(coupling, extra, backend):
    layer = make_layer(coupling, backend, extra)
    _, extra_maps = make_maps(extra)
    phi = random_phi(layer, extra_maps, (2, 7), torch.Generator().manual_seed(1))
    expected = dense_values(layer.dense_weights(), phi)
    got = layer.values(phi)
    assert got.shape == (2, 7, 4, layer.num_ovfs)
    torch.testing.assert_close(got.double(), expected, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("extra", [False, True], ids=["nav-only", "with-velocity-map"])
@pytest.mark.parametrize("coupling", COUPLINGS)
def test_action_values_are_the_desire_weighted_sum_of_dense_values(coupling, extra, backend):
    layer = make_layer(coupling, backend, extra)
    _, extra_maps = make_maps(extra)
    generator = torch.Generator().manual_seed(2)
    R, S, D = 2, 3, 6
    phi = random_phi(layer, extra_maps, (R, S), generator)
    tiles = torch.randint(0, layer.num_ovfs, (R, S, D), generator=generator)
    tiles[:, :, 1] = tiles[:, :, 0]  # a repeated tile adds up
    desire = torch.randn(R, S, D, generator=generator)
    desire[:, 1, 2:] = 0.0  # zero desire contributes nothing
    q = dense_values(layer.dense_weights(), phi)  # [R, S, A, K]
    picked = torch.gather(q, 3, tiles[:, :, None, :].expand(R, S, 4, D))  # [R, S, A, D]
    expected = torch.einsum("rsad,rsd->ra", picked, desire.double())
    got = layer.action_values(phi, tiles, desire)
    assert got.shape == (R, 4) and got.dtype == torch.float32
    torch.testing.assert_close(got.double(), expected, rtol=1e-5, atol=1e-5)


# ---------------------------------------------------------------------------------------------
# Learning: exactly the active rows of the taken action change, by alpha / n_k delta_k
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("extra", [False, True], ids=["nav-only", "with-velocity-map"])
@pytest.mark.parametrize("coupling", COUPLINGS)
def test_td_step_changes_exactly_the_active_rows_of_the_taken_action(coupling, extra, backend):
    layer = make_layer(coupling, backend, extra, num_runs=3)
    nav, extra_maps = make_maps(extra)
    mask = coupling_mask(nav, extra_maps, coupling)
    generator = torch.Generator().manual_seed(3)
    phi = random_phi(layer, extra_maps, (3, 1, 1), generator)  # one step, one stream
    next_phi = random_phi(layer, extra_maps, (3, 1, 1), generator)
    actions = torch.tensor([[0], [2], [3]])
    valid = torch.ones(3, 1, 1, dtype=torch.bool)
    before, raw_before = layer.dense_weights(), layer.weights.clone()
    expected = reference_td(before, mask, phi, actions, next_phi, valid, 0.3, 0.9)

    layer.td_update(phi, actions, next_phi, valid, alpha=0.3, gamma=0.9)

    after = layer.dense_weights()
    x = one_hot(phi[:, 0, 0], mask.shape[1]).bool()  # [R, F]
    taken = torch.nn.functional.one_hot(actions[:, 0], 4).bool()  # [R, A]
    support = taken[:, None, :, None] & mask[None, :, None, :] & x[:, None, None, :]
    assert torch.equal(after[~support], before[~support])  # bit for bit
    assert (after != before)[support].all()
    # Nothing else moved in storage either: per-map, an active feature's row of action a holds
    # the OVFs of its resolution; all-maps, it holds every OVF.
    per_feature = ([n * n for n in NAV_RESOLUTIONS] * (2 if extra else 1) if coupling == "per-map"
                   else [nav.num_features] * phi.shape[-1])
    changed = (layer.weights != raw_before).sum(dim=1)
    assert changed.tolist() == [sum(per_feature)] * 3
    torch.testing.assert_close(after.double(), expected, rtol=0, atol=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("extra", [False, True], ids=["nav-only", "with-velocity-map"])
@pytest.mark.parametrize("coupling", COUPLINGS)
def test_td_update_over_steps_and_streams_equals_the_dense_reference(coupling, extra, backend):
    layer = make_layer(coupling, backend, extra, num_runs=2)
    nav, extra_maps = make_maps(extra)
    generator = torch.Generator().manual_seed(4)
    R, T, S = 2, 4, 3
    phi = random_phi(layer, extra_maps, (R, T, S), generator)
    phi[:, 1, 1] = phi[:, 1, 0]  # two streams on the same features: their increments add up
    next_phi = random_phi(layer, extra_maps, (R, T, S), generator)
    next_phi[:, 2] = phi[:, 3]  # step 3 starts where step 2 ended
    actions = torch.randint(0, 4, (R, T), generator=generator)
    valid = torch.ones(R, T, S, dtype=torch.bool)
    valid[0, 1, 2] = valid[1, 3, 0] = False
    expected = reference_td(layer.dense_weights(), coupling_mask(nav, extra_maps, coupling),
                            phi, actions, next_phi, valid, 0.2, 0.95)
    layer.td_update(phi, actions, next_phi, valid, alpha=0.2, gamma=0.95)
    torch.testing.assert_close(layer.dense_weights().double(), expected, rtol=0, atol=1e-5)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("coupling", COUPLINGS)
def test_invalid_transitions_leave_the_weights_untouched(coupling, backend):
    layer = make_layer(coupling, backend, extra=True)
    _, extra_maps = make_maps(True)
    generator = torch.Generator().manual_seed(5)
    phi = random_phi(layer, extra_maps, (2, 3, 2), generator)
    next_phi = random_phi(layer, extra_maps, (2, 3, 2), generator)
    before = layer.weights.clone()
    error = layer.td_update(phi, torch.zeros(2, 3, dtype=torch.long), next_phi,
                            torch.zeros(2, 3, 2, dtype=torch.bool), alpha=0.5, gamma=0.9)
    assert torch.equal(layer.weights, before)
    assert torch.isnan(error).all()


@pytest.mark.skipif(not numba_available(), reason="numba is not installed")
@pytest.mark.parametrize(
    ("coupling", "extra"),
    [("per-map", False), ("per-map", True), ("all-maps", False), ("all-maps", True)],
)
def test_numba_and_torch_backends_agree_on_many_steps(coupling, extra):
    layers = {b: make_layer(coupling, b, extra, num_runs=3, seed=6) for b in ("numba", "torch")}
    _, extra_maps = make_maps(extra)
    generator = torch.Generator().manual_seed(7)
    R, T, S = 3, 12, 4
    phi = random_phi(layers["torch"], extra_maps, (R, T, S), generator)
    phi[:, :, 3] = phi[:, :, 0]  # shared rows within a step
    next_phi = random_phi(layers["torch"], extra_maps, (R, T, S), generator)
    actions = torch.randint(0, 4, (R, T), generator=generator)
    valid = torch.rand(R, T, S, generator=generator) > 0.25
    valid[2, -1] = False  # a run with nothing to learn on the last step
    errors = {
        b: layer.td_update(phi, actions, next_phi, valid, alpha=0.3, gamma=0.9)
        for b, layer in layers.items()
    }
    untrained = make_layer(coupling, "torch", extra, num_runs=3, seed=6)
    assert not torch.equal(layers["torch"].weights, untrained.weights)  # it did learn
    if coupling == "per-map" and not extra:
        # Each OVF reads one row: both backends do the very same float32 arithmetic.
        assert torch.equal(layers["numba"].weights, layers["torch"].weights)
    else:
        torch.testing.assert_close(layers["numba"].weights, layers["torch"].weights,
                                   rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(errors["numba"], errors["torch"], rtol=1e-5, atol=1e-6,
                               equal_nan=True)


@pytest.mark.skipif(not numba_available(), reason="numba is not installed")
@pytest.mark.parametrize("coupling", COUPLINGS)
def test_numba_and_torch_backends_agree_on_action_values(coupling):
    layers = {b: make_layer(coupling, b, True, num_runs=3, seed=8) for b in ("numba", "torch")}
    _, extra_maps = make_maps(True)
    generator = torch.Generator().manual_seed(9)
    phi = random_phi(layers["torch"], extra_maps, (3, 4), generator)
    tiles = torch.randint(0, layers["torch"].num_ovfs, (3, 4, 5), generator=generator)
    desire = torch.randn(3, 4, 5, generator=generator)
    torch.testing.assert_close(layers["numba"].action_values(phi, tiles, desire),
                               layers["torch"].action_values(phi, tiles, desire))


@pytest.mark.skipif(not numba_available(), reason="numba is not installed")
@pytest.mark.parametrize("coupling", COUPLINGS)
def test_numba_results_do_not_depend_on_the_thread_count(coupling):
    import numba

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("numba has a single thread here")
    _, extra_maps = make_maps(True)
    results, before = [], numba.get_num_threads()
    try:
        for threads in (1, 2):
            numba.set_num_threads(threads)
            layer = make_layer(coupling, "numba", True, num_runs=4, seed=10)
            generator = torch.Generator().manual_seed(11)
            phi = random_phi(layer, extra_maps, (4, 6, 3), generator)
            next_phi = random_phi(layer, extra_maps, (4, 6, 3), generator)
            actions = torch.randint(0, 4, (4, 6), generator=generator)
            valid = torch.ones(4, 6, 3, dtype=torch.bool)
            layer.td_update(phi, actions, next_phi, valid, 0.3, 0.9)
            tiles = torch.randint(0, layer.num_ovfs, (4, 3, 5), generator=generator)
            q = layer.action_values(phi[:, 0], tiles, torch.randn(4, 3, 5, generator=generator))
            results.append((layer.weights.clone(), q))
    finally:
        numba.set_num_threads(before)
    assert torch.equal(results[0][0], results[1][0])
    assert torch.equal(results[0][1], results[1][1])


# ---------------------------------------------------------------------------------------------
# Convergence: a G x G grid world whose distances are known
# ---------------------------------------------------------------------------------------------

MOVES = torch.tensor([[0, -1], [0, 1], [1, 0], [-1, 0]])  # N (-y), S (+y), E (+x), W (-x)


class Grid:
    """G x G cells covering [0, 1]^2; an action moves one cell, or stays put at a wall.

    ``targets`` are the tabular Q values: Q_k(x, a) = gamma ** (steps_to_reach - 1), where
    steps_to_reach = 1 + (Manhattan distance from the cell after a to the nearest cell of tile k).
    """

    def __init__(self, g: int, m: MultiResolutionMap, gamma: float) -> None:
        self.g, self.map, self.gamma = g, m, gamma
        iy, ix = torch.meshgrid(torch.arange(g), torch.arange(g), indexing="ij")
        self.cells = torch.stack([ix.reshape(-1), iy.reshape(-1)], dim=-1)  # [P, 2] (i_x, i_y)
        P = len(self.cells)
        self.after = (self.cells[:, None, :] + MOVES[None]).clamp(0, g - 1)  # [P, A, 2]
        self.phi = m.indices(self.centre(self.cells))  # [P, M]
        self.next_phi = m.indices(self.centre(self.after))  # [P, A, M]
        # Which cells each tile covers (a cell is in the tile its centre lies in).
        inside = torch.zeros(P, m.num_features, dtype=torch.bool)
        inside.scatter_(1, self.phi, True)
        manhattan = (self.cells[:, None, :] - self.cells[None, :, :]).abs().sum(-1)  # [P, P]
        # distance[p, k]: Manhattan distance from cell p to the nearest cell q of tile k.
        far = torch.tensor(10 * g)
        self.distance = torch.where(inside[None], manhattan[:, :, None], far).amin(1)  # [P, K]
        after_index = self.after[..., 1] * g + self.after[..., 0]  # [P, A]
        self.targets = gamma ** self.distance[after_index].double()  # [P, A, K]

    def centre(self, cells: torch.Tensor) -> torch.Tensor:
        return (cells.double() + 0.5) / self.g

    def sweeps(self, count: int):
        """Every (cell, action) once per sweep: step t takes action t % 4 from every cell."""
        P = len(self.cells)
        phi = self.phi[None, None].expand(count, 4, P, -1).reshape(1, 4 * count, P, -1)
        next_phi = self.next_phi.transpose(0, 1)[None].expand(count, 4, P, -1)
        actions = torch.arange(4).repeat(count)[None]
        valid = torch.ones(1, 4 * count, P, dtype=torch.bool)
        return phi, actions, next_phi.reshape(1, 4 * count, P, -1), valid

    def learned(self, layer: OVFLayer) -> torch.Tensor:
        return layer.values(self.phi[None])[0].double()  # [P, A, K]


def test_per_map_tabular_ovfs_learn_gamma_to_the_steps_to_reach_every_tile():
    g, gamma = 5, 0.9
    grid = Grid(g, TileMap(g), gamma)
    layer = OVFLayer(grid.map, coupling="per-map")
    # alpha = 1 on a tabular learner is value iteration: exact after the longest path (8 steps).
    layer.td_update(*grid.sweeps(2 * g), alpha=1.0, gamma=gamma)
    learned = grid.learned(layer)
    torch.testing.assert_close(learned, grid.targets, rtol=0, atol=1e-6)
    # Spot checks of the formula: from cell (0, 0), E lands in tile (1, 0): 1 step, value 1;
    # tile (4, 4) is 1 + 7 steps away after E, so gamma ** 7.
    assert learned[0, 2, 1] == pytest.approx(1.0)
    assert learned[0, 2, 24] == pytest.approx(gamma**7)
    # Against a wall the agent stays: N from (0, 0) to reach (0, 0) itself is 1 step.
    assert learned[0, 0, 0] == pytest.approx(1.0)


def test_per_map_finest_resolution_is_tabular_whatever_the_coarser_ones_learn():
    g, gamma = 6, 0.9
    grid = Grid(g, MultiResolutionMap((2, 3, 6), 0.0, 1.0), gamma)
    layer = OVFLayer(grid.map, coupling="per-map")
    alone = OVFLayer(TileMap(6), coupling="per-map", backend=layer.backend)
    transitions = grid.sweeps(150)
    layer.td_update(*transitions, alpha=0.2, gamma=gamma)
    fine = slice(4 + 9, 4 + 9 + 36)
    phi, actions, next_phi, valid = transitions
    alone.td_update(phi[..., 2:] - 13, actions, next_phi[..., 2:] - 13, valid, 0.2, gamma)
    learned = grid.learned(layer)
    # The finest OVFs read only their own features: exactly a 6 x 6 tabular learner.
    assert torch.equal(learned[..., fine], alone.values(grid.phi[None, :, 2:] - 13)[0].double())
    torch.testing.assert_close(learned[..., fine], grid.targets[..., fine], rtol=0, atol=1e-4)
    # The coarse OVFs see a 6 x 6 world through 2 x 2 and 3 x 3 tiles: an approximation, but
    # still a probability-like discounted value.
    assert learned.min() >= 0 and learned.max() <= 1 + 1e-5


def test_all_maps_tile_coding_converges_to_the_tabular_values_and_acts_greedily_toward_tiles():
    g, gamma = 6, 0.9
    grid = Grid(g, MultiResolutionMap((2, 3, 6), 0.0, 1.0), gamma)
    layer = OVFLayer(grid.map, coupling="all-maps")
    layer.td_update(*grid.sweeps(20), alpha=0.2, gamma=gamma)
    early = (grid.learned(layer) - grid.targets).abs().max()
    layer.td_update(*grid.sweeps(180), alpha=0.2, gamma=gamma)
    learned = grid.learned(layer)
    final = (learned - grid.targets).abs().max()
    # The finest resolution makes every target representable, so the error goes to ~0.
    assert final < 2e-3 < early / 10
    # Greedy on each OVF from each cell outside its tile: a move that shortens the way there.
    greedy = learned.argmax(dim=1)  # [P, K]
    after = grid.after[torch.arange(len(grid.cells))[:, None], greedy]  # [P, K, 2]
    after_index = after[..., 1] * g + after[..., 0]
    closer = grid.distance.gather(0, after_index) == grid.distance - 1
    outside = grid.distance > 0
    assert closer[outside].all()


# ---------------------------------------------------------------------------------------------
# Errors
# ---------------------------------------------------------------------------------------------


def test_bad_coupling_backend_or_sizes_raise_naming_them():
    nav = MultiResolutionMap((2, 3), 0.0, 1.0)
    with pytest.raises(ValueError, match=re.escape("got coupling='dense'")):
        OVFLayer(nav, coupling="dense")
    with pytest.raises(ValueError, match=re.escape("got backend='cuda'")):
        OVFLayer(nav, backend="cuda")
    for name, value in (("num_runs", 0), ("num_runs", 2.0), ("num_actions", 0)):
        message = f"{name} must be an integer >= 1, got {name}={value!r}"
        with pytest.raises(ValueError, match=re.escape(message)):
            OVFLayer(nav, **{name: value})


def test_per_map_coupling_needs_extra_maps_with_as_many_resolutions():
    nav = MultiResolutionMap((2, 3), 0.0, 1.0)
    with pytest.raises(ValueError, match=re.escape("got a map with resolutions=(2, 3, 5)")):
        OVFLayer(nav, [MultiResolutionMap((2, 3, 5))], coupling="per-map")
    OVFLayer(nav, [MultiResolutionMap((2, 3, 5))], coupling="all-maps")  # any map is fine


@pytest.mark.parametrize(
    "phi",
    [
        torch.zeros(2, 3, 2, dtype=torch.int32),
        torch.zeros(2, 3, 2),
        torch.zeros(2, 3, 3, dtype=torch.long),
        torch.zeros(1, 3, 2, dtype=torch.long),
        torch.zeros(2, 2, dtype=torch.long),
    ],
    ids=["int32", "float", "wrong-n", "wrong-runs", "wrong-dims"],
)
def test_bad_phi_raises_naming_it(phi):
    layer = OVFLayer(MultiResolutionMap((2, 3), 0.0, 1.0), num_runs=2, backend="torch")
    message = "phi must be a LongTensor of 3 dims [R=2, ..., n=2] of active features"
    with pytest.raises(ValueError, match=re.escape(message)):
        layer.values(phi)
    good = torch.zeros(2, 1, 3, 2, dtype=torch.long)
    actions, valid = torch.zeros(2, 1, dtype=torch.long), torch.ones(2, 1, 3, dtype=torch.bool)
    with pytest.raises(ValueError, match=re.escape("phi must be a LongTensor of 4 dims")):
        layer.td_update(phi[:, None], actions, good, valid, 0.1, 0.9)
    with pytest.raises(ValueError, match=re.escape("next_phi must be a LongTensor of 4 dims")):
        layer.td_update(good, actions, phi[:, None], valid, 0.1, 0.9)


def test_td_update_with_mismatched_actions_or_valid_raises():
    layer = OVFLayer(MultiResolutionMap((2, 3), 0.0, 1.0), num_runs=2, backend="torch")
    phi = torch.zeros(2, 4, 3, 2, dtype=torch.long)
    message = "td_update needs phi and next_phi [R, T, S, n], actions [R, T], valid [R, T, S]"
    with pytest.raises(ValueError, match=re.escape(message)):
        layer.td_update(phi, torch.zeros(2, 3, dtype=torch.long), phi,
                        torch.ones(2, 4, 3, dtype=torch.bool), 0.1, 0.9)
    with pytest.raises(ValueError, match=re.escape(message)):
        layer.td_update(phi, torch.zeros(2, 4, dtype=torch.long), phi,
                        torch.ones(2, 4, dtype=torch.bool), 0.1, 0.9)


# ---------------------------------------------------------------------------------------------
# Option: count-based step sizes
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("backend", BACKENDS)
def test_count_step_size_makes_a_new_rows_value_the_mean_of_its_targets(backend):
    m = TileMap(4, 0.0, 4.0)
    layer = OVFLayer(m, num_runs=1, backend=backend, step_size="count")
    x, a = m.indices(torch.tensor([[0.5, 0.5]])), 2
    # From tile 0, action 2 arrives twice in tile 1 and once in tile 4 (three transitions).
    arrivals = [[1.5, 0.5], [1.5, 0.5], [0.5, 1.5]]
    for p in arrivals:
        nxt = m.indices(torch.tensor([p]))
        layer.td_update(x.view(1, 1, 1, 1), torch.tensor([[a]]), nxt.view(1, 1, 1, 1),
                        torch.ones(1, 1, 1, dtype=torch.bool), alpha=0.01, gamma=0.9)
    q = layer.values(x.view(1, 1, 1))[0, 0, a]  # [K]
    # Sample means (steps 1, 1/2, 1/3), not alpha-sized steps from zero.
    torch.testing.assert_close(q[1], torch.tensor(2 / 3))
    torch.testing.assert_close(q[4], torch.tensor(1 / 3))
    assert layer.update_counts[0, int(x) * 4 + a] == 3
    constant = OVFLayer(m, num_runs=1, backend=backend)
    for p in arrivals:
        nxt = m.indices(torch.tensor([p]))
        constant.td_update(x.view(1, 1, 1, 1), torch.tensor([[a]]), nxt.view(1, 1, 1, 1),
                           torch.ones(1, 1, 1, dtype=torch.bool), alpha=0.01, gamma=0.9)
    assert constant.values(x.view(1, 1, 1))[0, 0, a, 1] < 0.03


@pytest.mark.skipif(not numba_available(), reason="numba is not installed")
@pytest.mark.parametrize("extra", [False, True], ids=["nav-only", "with-velocity-map"])
@pytest.mark.parametrize("coupling", COUPLINGS)
def test_count_step_size_backends_agree(coupling, extra):
    nav, extra_maps = make_maps(extra)
    layers = [OVFLayer(nav, extra_maps, coupling=coupling, num_runs=2, backend=b,
                       step_size="count") for b in ("torch", "numba")]
    generator = torch.Generator().manual_seed(3)
    phi = random_phi(layers[0], extra_maps, (2, 30, 2), generator)
    next_phi = random_phi(layers[0], extra_maps, (2, 30, 2), generator)
    actions = torch.randint(0, 4, (2, 30), generator=generator)
    valid = torch.rand(2, 30, 2, generator=generator) > 0.2
    for layer in layers:
        layer.td_update(phi, actions, next_phi, valid, 0.05, 0.9)
    torch.testing.assert_close(layers[0].weights, layers[1].weights, atol=1e-6, rtol=0)
    assert torch.equal(layers[0].update_counts, layers[1].update_counts)
    assert layers[0].update_counts.sum() == valid.sum() * phi.shape[-1]


def test_bad_step_size_raises():
    message = "step_size must be one of ('constant', 'count'), got step_size='adam'"
    with pytest.raises(ValueError, match=re.escape(message)):
        OVFLayer(TileMap(2), step_size="adam")
