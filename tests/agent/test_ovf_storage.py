"""Sparse OVF storage (rows stored on first write) against the dense layout, in both
implementations: the same values, TD errors and actions to the bit; hand-computed first writes;
memory accounting; state round trips between the layouts (docs/design.md, "OVF storage")."""

from __future__ import annotations

import pytest
import torch
from ovf_helpers import BACKENDS, one_numba_thread  # noqa: F401 (an autouse fixture)

from neorl_torch.agent.ovf import UNSTORED, OVFLayer
from neorl_torch.nres.tile_map import MultiResolutionMap

NAV = (2, 3, 5)
EXTRA = (2, 3, 4)


def make_layer(storage, backend, coupling="per-map", num_runs=3, step_size="constant",
               extra=True):
    nav = MultiResolutionMap(NAV, 0.0, 1.0)
    extra_maps = (MultiResolutionMap(EXTRA, -5.0, 5.0),) if extra else ()
    return OVFLayer(nav, extra_maps, coupling=coupling, num_runs=num_runs, backend=backend,
                    storage=storage, step_size=step_size)


def random_phi(layer, shape, generator):
    parts, offset = [], 0
    maps = (layer.target_map, *([MultiResolutionMap(EXTRA, -5.0, 5.0)]
                                if layer.num_slots > len(NAV) else []))
    for m in maps:
        # points in a corner of each map: most features are never visited
        u = torch.rand(*shape, 2, generator=generator, dtype=torch.float64) * 0.6
        parts.append(m.indices(m.lo + u * (m.hi - m.lo)) + offset)
        offset += m.num_features
    return torch.cat(parts, dim=-1)


def train(layer, batches, seed=0, runs=None):
    """TD batches [R, T=3, S=2] from (seed, run), whatever the runs beside it; their errors."""
    runs = list(range(layer.num_runs)) if runs is None else runs
    errors = []
    for i in range(batches):
        parts = []
        for run in runs:
            g = torch.Generator().manual_seed(1000 * seed + 97 * i + run)
            phi, next_phi = random_phi(layer, (1, 3, 2), g), random_phi(layer, (1, 3, 2), g)
            actions = torch.randint(0, layer.num_actions, (1, 3), generator=g)
            valid = torch.rand(1, 3, 2, generator=g) > 0.15
            parts.append((phi, actions, next_phi, valid))
        phi, actions, next_phi, valid = (torch.cat(x) for x in zip(*parts, strict=True))
        errors.append(layer.td_update(phi, actions, next_phi, valid, alpha=0.3, gamma=0.9))
    return torch.nan_to_num(torch.stack(errors), nan=-1.0)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("coupling", ["per-map", "all-maps"])
@pytest.mark.parametrize("step_size", ["constant", "count"])
def test_sparse_learns_and_acts_as_dense_to_the_bit(backend, coupling, step_size):
    dense = make_layer("dense", backend, coupling, step_size=step_size)
    sparse = make_layer("sparse", backend, coupling, step_size=step_size)
    assert torch.equal(train(dense, 12), train(sparse, 12))
    assert torch.equal(dense.dense_weights(), sparse.dense_weights())
    assert dense.dense_weights().abs().sum() > 0
    g = torch.Generator().manual_seed(5)
    phi = random_phi(dense, (3, 4), g)
    assert torch.equal(dense.values(phi), sparse.values(phi))
    tiles = torch.randint(0, dense.num_ovfs, (3, 4, 6), generator=g)
    desire = torch.randn(3, 4, 6, generator=g)
    assert torch.equal(dense.action_values(phi, tiles, desire),
                       sparse.action_values(phi, tiles, desire))
    assert torch.equal(dense.values_of_run(1, phi[1]), sparse.values_of_run(1, phi[1]))
    # most features were never written: the sparse layer holds a fraction of the dense bytes
    assert (sparse.stored_bytes() < 0.7 * dense.stored_bytes()).all()


@pytest.mark.parametrize("step_size", ["constant", "count"])
def test_compiled_and_reference_store_the_same_rows_in_the_same_places(step_size):
    """The same rows at the same offsets; the values as close as the twins are (test_ovf.py:
    bit for bit where each OVF reads one row, float32 rounding where it sums several)."""
    layers = [make_layer("sparse", b, step_size=step_size) for b in ("numba", "torch")]
    errors = [train(layer, 10) for layer in layers]
    torch.testing.assert_close(*errors, rtol=1e-5, atol=1e-6)
    assert torch.equal(layers[0].rows, layers[1].rows)
    assert torch.equal(layers[0].used, layers[1].used)
    used = int(layers[0].used.max())
    torch.testing.assert_close(layers[0].weights[:, :used], layers[1].weights[:, :used],
                               rtol=1e-5, atol=1e-6)
    one_row = [make_layer("sparse", b, step_size=step_size, extra=False) for b in
               ("numba", "torch")]
    torch.testing.assert_close(*[train(layer, 10) for layer in one_row], rtol=1e-5, atol=1e-6)
    assert torch.equal(one_row[0].rows, one_row[1].rows)
    assert torch.equal(one_row[0].weights, one_row[1].weights)


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_run_stores_the_same_rows_in_a_chunk_as_alone(backend):
    chunk = make_layer("sparse", backend, num_runs=3)
    train(chunk, 10, runs=[0, 1, 2])
    alone = make_layer("sparse", backend, num_runs=1)
    train(alone, 10, runs=[2])
    assert torch.equal(chunk.rows[2], alone.rows[0])
    assert int(chunk.used[2]) == int(alone.used[0])
    n = int(alone.used[0])
    assert torch.equal(chunk.weights[2, :n], alone.weights[0, :n])


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_first_write_stores_a_row_of_zeros_plus_the_update(backend):
    """One map N = 2 (4 tiles, 4 features), one run, per-map: by hand.

    From x in tile 0 with action 2 to x' in tile 3: c_3 = 1, every other target gamma * max 0 = 0,
    so delta = (0, 0, 0, 1) and the row of (feature 0, action 2) becomes alpha * delta; the
    feature row (4 actions x 4 OVFs = 16 weights) is appended after the zero row (16 zeros).
    """
    layer = OVFLayer(MultiResolutionMap((2,), 0.0, 1.0), num_runs=1, backend=backend,
                     storage="sparse")
    assert layer.weights.shape == (1, 16) and int(layer.used[0]) == 16
    phi, next_phi = torch.tensor([[[[0]]]]), torch.tensor([[[[3]]]])
    error = layer.td_update(phi, torch.tensor([[2]]), next_phi, torch.tensor([[[True]]]),
                            alpha=0.5, gamma=0.9)
    assert error.tolist() == [0.25]  # mean |delta| over the 4 OVFs
    assert layer.rows.tolist() == [[16, UNSTORED, UNSTORED, UNSTORED]]
    assert int(layer.used[0]) == 32 and layer.stored_bytes().tolist() == [128]
    assert torch.equal(layer.weights[0, :16], torch.zeros(16))  # the zero row stays zero
    row = layer.weights[0, 16:32].view(4, 4)  # [action, OVF]
    expected = torch.zeros(4, 4)
    expected[2, 3] = 0.5
    assert torch.equal(row, expected)
    # A second step from feature 3 (not stored) to feature 0: its max reads the stored row.
    layer.td_update(next_phi, torch.tensor([[1]]), phi, torch.tensor([[[True]]]), alpha=0.5,
                    gamma=0.9)
    assert layer.rows.tolist() == [[16, UNSTORED, UNSTORED, 32]]
    second = layer.weights[0, 32:48].view(4, 4)
    # delta_k = c_k + gamma max_b Q_k(x'=0, b) - 0: c_0 = 1; OVF 3: 0.9 * 0.5
    assert torch.equal(second[1], torch.tensor([0.5, 0.0, 0.0, 0.5 * 0.9 * 0.5]))
    assert torch.equal(second[[0, 2, 3]], torch.zeros(3, 4))


@pytest.mark.parametrize("backend", BACKENDS)
def test_invalid_transitions_store_no_rows(backend):
    layer = make_layer("sparse", backend)
    g = torch.Generator().manual_seed(2)
    phi = random_phi(layer, (3, 3, 2), g)
    layer.td_update(phi, torch.zeros(3, 3, dtype=torch.long), phi,
                    torch.zeros(3, 3, 2, dtype=torch.bool), alpha=0.1, gamma=0.9)
    assert (layer.rows == UNSTORED).all()
    assert layer.used.tolist() == [layer.zero_row_length] * 3


def test_the_pool_grows_for_all_runs_and_keeps_the_stored_rows():
    layer = make_layer("sparse", "torch")
    held = [layer.weights.shape[1]]
    for seed in range(6):
        train(layer, 2, seed=seed)
        held.append(layer.weights.shape[1])
        assert (layer.used <= layer.weights.shape[1]).all()
    assert held == sorted(held) and held[-1] > held[0]
    dense = make_layer("dense", "torch")
    for seed in range(6):
        train(dense, 2, seed=seed)
    assert torch.equal(dense.dense_weights(), layer.dense_weights())


@pytest.mark.parametrize("backend", BACKENDS)
def test_state_round_trips_between_the_layouts(backend):
    sparse = make_layer("sparse", backend, step_size="count")
    train(sparse, 8)
    dense = make_layer("dense", backend, step_size="count")
    dense.load_state_dict(sparse.state_dict())  # sparse -> dense
    assert torch.equal(dense.dense_weights(), sparse.dense_weights())
    again = make_layer("sparse", backend, step_size="count")
    again.load_state_dict(dense.state_dict())  # dense (older files) -> sparse
    assert torch.equal(again.dense_weights(), sparse.dense_weights())
    assert (again.used <= sparse.used).all()  # only rows holding a non-zero come back
    copy = make_layer("sparse", backend, step_size="count")
    copy.load_state_dict(sparse.state_dict())  # sparse -> sparse, a pool of any length
    assert torch.equal(copy.rows, sparse.rows) and torch.equal(copy.used, sparse.used)
    # and all of them learn on identically
    assert torch.equal(train(copy, 4, seed=9), train(dense, 4, seed=9))
    train(again, 4, seed=9)
    assert torch.equal(copy.dense_weights(), dense.dense_weights())
    assert torch.equal(again.dense_weights(), dense.dense_weights())


def test_a_state_whose_rows_point_outside_the_pool_is_refused():
    layer = make_layer("sparse", "torch")
    train(layer, 3)
    state = {k: v.clone() for k, v in layer.state_dict().items()}
    state["rows"][1, 4] = state["weights"].shape[1]
    with pytest.raises(ValueError, match=r"rows\[1, 4\] = \d+ points outside its pool"):
        make_layer("sparse", "torch").load_state_dict(state)
    state = {k: v.clone() for k, v in layer.state_dict().items()}
    state["weights"][0, 0] = 1.0
    with pytest.raises(ValueError, match=r"must start with \d+ zeros"):
        make_layer("sparse", "torch").load_state_dict(state)


def test_block_weights_and_bad_storage_are_refused_naming_them():
    with pytest.raises(ValueError, match="block_weights views the dense layout"):
        make_layer("sparse", "torch").block_weights(0)
    with pytest.raises(ValueError, match=r"storage must be one of \('dense', 'sparse'\), got "
                                         r"storage='tree'"):
        make_layer("tree", "torch")
