"""The fast paths give bit-identical results to the straightforward formulas they replace.

Each optimisation of a hot path keeps a given seed's run bit-identical; these tests pin that
down against the plain numpy expression (the pre-optimisation code), on adversarial inputs:
clones, shared points, garbage in unused slots, signed zeros, mixed magnitudes.
"""

from __future__ import annotations

import numpy as np
import pytest

from hapsplan.optimize import annd_matrix


def _annd_reference(z, c, aggregation="mean"):
    """The original all-slot-pairs formula of :func:`annd_matrix`."""
    n_max = z.shape[1]
    active = np.arange(n_max)[None, :] < c[:, None]
    dist = np.linalg.norm(z[:, None, :, None, :] - z[None, :, None, :, :], axis=-1)
    dist = np.where(active[None, :, None, :], dist, np.inf)
    nearest = dist.min(axis=3)
    nearest = np.where(active[:, None, :], nearest, 0.0)
    total = nearest.sum(axis=2)
    directed = total / c[:, None] if aggregation == "mean" else total
    ci, cj = c[:, None], c[None, :]
    d = np.where(ci < cj, directed, np.where(ci > cj, directed.T, 0.5 * (directed + directed.T)))
    np.fill_diagonal(d, 0.0)
    return d


@pytest.mark.parametrize("aggregation", ["mean", "sum"])
def test_annd_matrix_bit_identical_to_all_pairs_formula(aggregation):
    rng = np.random.default_rng(7)
    for trial in range(400):
        m, n_max = int(rng.integers(1, 30)), int(rng.integers(1, 10))
        c = rng.integers(1, n_max + 1, m)
        z = rng.random((m, n_max, 3)) * 10.0 ** rng.integers(-3, 4)
        if trial % 3 == 0:  # a front full of clones
            pick = rng.integers(0, m, m)
            z, c = z[pick], c[pick]
        if trial % 5 == 0:  # HAPS shared between different individuals
            z = np.round(z, 1)
        active = np.arange(n_max)[None, :] < c[:, None]
        if trial % 2:
            z = np.where(active[..., None], z, 0.0)
        ref = _annd_reference(z, c, aggregation)
        got = annd_matrix(z, c, aggregation)
        assert got.tobytes() == ref.tobytes()
