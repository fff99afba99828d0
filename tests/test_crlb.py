"""3D CRLB closed form against independent computations (``docs/theory.md`` §5).

The closed-form DOP geometries and the gnss_lib_py DOP vector are in ``tests/validation/``.
"""

import numpy as np
import pytest

from hapsplan import crlb_3d_m
from hapsplan.crlb import crlb_3d_from_sums, fisher_matrix, fisher_sums


def unit(az_deg, el_deg):
    az, el = np.radians(az_deg), np.radians(el_deg)
    return np.stack([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)], -1)


def pdop_by_inverse(u):
    """Independent PDOP: invert the unweighted normal matrix with +u rows (RTKLIB sign)."""
    h = np.column_stack([u, np.ones(len(u))])
    q = np.linalg.inv(h.T @ h)
    return np.sqrt(np.trace(q[:3, :3]))


@pytest.mark.parametrize("sigma_m", [7.0, 10.0, 21.1825])
def test_equal_sigma_all_los_is_sigma_times_pdop(sigma_m):
    rng = np.random.default_rng(3)
    for _ in range(50):
        k = rng.integers(4, 14)
        u = unit(rng.uniform(0, 360, k), rng.uniform(10, 90, k))
        assert crlb_3d_m(u, np.full(k, sigma_m**-2)) == pytest.approx(
            sigma_m * pdop_by_inverse(u), rel=1e-9
        )


def test_weighted_against_numpy_inverse_batched():
    rng = np.random.default_rng(4)
    u = unit(rng.uniform(0, 360, (30, 20, 12)), rng.uniform(5, 90, (30, 20, 12)))
    psi = rng.choice([0.01, 0.0022286726, 0.0204, 0.0046784549], size=(30, 20, 12))
    fim = fisher_matrix(u, psi)
    ref = np.sqrt(np.trace(np.linalg.inv(fim)[..., :3, :3], axis1=-2, axis2=-1))
    np.testing.assert_allclose(crlb_3d_m(u, psi), ref, rtol=1e-9)


def test_sign_of_h_and_rotation_do_not_matter():
    rng = np.random.default_rng(6)
    u = unit(rng.uniform(0, 360, 8), rng.uniform(10, 90, 8))
    psi = rng.uniform(0.002, 0.02, 8)
    # flipping all u is the reparametrisation diag(-1,-1,-1,1)
    assert crlb_3d_m(-u, psi) == pytest.approx(crlb_3d_m(u, psi), rel=1e-12)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    assert crlb_3d_m(u @ q.T, psi) == pytest.approx(crlb_3d_m(u, psi), rel=1e-10)


def test_unobservable_is_inf():
    u = unit(np.array([0, 120, 240.0]), np.array([30, 30, 30.0]))
    assert np.isinf(crlb_3d_m(u, np.full(3, 0.01)))  # three links
    u4 = unit(np.array([0, 90, 180, 270.0]), np.array([20, 20, 20, 20.0]))
    # four links but the fourth carries no information
    assert np.isinf(crlb_3d_m(u4, np.array([0.01, 0.01, 0.01, 0.0])))
    # four links on one cone around the zenith: height and clock are inseparable
    assert np.isinf(crlb_3d_m(u4, np.full(4, 0.01)))
    # all sources in one direction
    same = np.repeat(unit(np.array([10.0]), np.array([40.0])), 6, axis=0)
    assert np.isinf(crlb_3d_m(same, np.full(6, 0.01)))


def test_sums_add_like_link_sets():
    rng = np.random.default_rng(8)
    u = unit(rng.uniform(0, 360, 10), rng.uniform(10, 90, 10))
    psi = rng.uniform(0.002, 0.02, 10)
    total = fisher_sums(u[:6], psi[:6]) + fisher_sums(u[6:], psi[6:])
    assert crlb_3d_from_sums(total, 10) == pytest.approx(crlb_3d_m(u, psi), rel=1e-12)


def test_fisher_matrix_of_one_link_by_hand():
    # h = [-u, 1] with u = (0, 0.6, 0.8) and psi = 2: I = psi h^T h
    i = fisher_matrix(np.array([[0.0, 0.6, 0.8]]), np.array([2.0]))
    h = np.array([0.0, -0.6, -0.8, 1.0])
    np.testing.assert_allclose(i, 2.0 * np.outer(h, h), rtol=0, atol=1e-15)
    assert i[1, 3] == pytest.approx(-1.2) and i[2, 3] == pytest.approx(-1.6)


def _schur_ratio(u, psi):
    """det S / (tr S / 3)^3 of the position block's Schur complement, with numpy."""
    i = fisher_matrix(u, psi)
    s = i[:3, :3] - np.outer(i[:3, 3], i[3, :3]) / i[3, 3]
    return np.linalg.det(s) / (np.trace(s) / 3.0) ** 3


@pytest.mark.parametrize("psi", [1e-4, 1.0, 1e3])
def test_near_singular_geometry_follows_the_relative_determinant_rule(psi):
    """Five sources on one cone about the zenith except one lifted by epsilon: the geometry
    is singular at epsilon = 0 and ``det S / (tr S / 3)^3`` grows like epsilon^2. The bound
    is finite exactly when that ratio exceeds SINGULAR_RELATIVE_DET (1e-12), whatever the
    weight's scale; just above the rule the closed form agrees with a numpy inverse."""
    from hapsplan.crlb import SINGULAR_RELATIVE_DET

    def geometry(eps):
        return unit([0.0, 72.0, 144.0, 216.0, 288.0], [30.0, 30.0, 30.0, 30.0, 30.0 + eps])

    w = np.full(5, psi)
    # find the epsilon where the ratio is 1e-12 (ratio ~ eps^2), then step either side
    eps0 = 1e-3
    eps_at = eps0 * np.sqrt(SINGULAR_RELATIVE_DET / _schur_ratio(geometry(eps0), w))
    for factor, finite in ((1.25, True), (0.8, False)):  # ratio 1.56e-12 and 0.64e-12
        u = geometry(factor * eps_at)
        ratio = _schur_ratio(u, w)
        assert (ratio > SINGULAR_RELATIVE_DET) == finite
        got = crlb_3d_m(u, w)
        if finite:
            ref = np.sqrt(np.trace(np.linalg.inv(fisher_matrix(u, w))[:3, :3]))
            assert got == pytest.approx(ref, rel=1e-3)
        else:
            assert got == np.inf


def test_unobservable_sums_raise_no_floating_point_warnings():
    import warnings

    u = unit([0.0, 90.0, 180.0, 270.0, 0.0], [20.0, 20.0, 20.0, 20.0, 90.0])
    sums = np.stack(
        [
            fisher_sums(u, np.zeros(5)),  # no information: c = 0, 0/0 everywhere
            fisher_sums(u[:3], np.ones(3)),  # three links: det S = 0
            fisher_sums(u, np.full(5, 0.01)),
        ]
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = crlb_3d_from_sums(sums, np.array([0, 3, 5]))
    assert out[0] == np.inf and out[1] == np.inf and np.isfinite(out[2])


def test_sliced_sums_cover_many_blocks_and_empty_link_sets():
    """The fast per-slice sum over more rows than three of its blocks (4096 rows each), and
    over no links at all (a satellite-only batch has K = 0 HAPS links): numpy's own sums."""
    from hapsplan.crlb import _sum_last_axis

    rng = np.random.default_rng(9)
    for shape in [(13_000, 3), (9_000, 12), (4, 2_600, 5)]:
        a = rng.standard_normal(shape)
        assert _sum_last_axis(a).tobytes() == a.sum(-1).tobytes()
    empty = np.zeros((5, 0))
    assert _sum_last_axis(empty).tobytes() == np.zeros(5).tobytes()
    sums = fisher_sums(np.zeros((5, 0, 3)), np.zeros((5, 0)))
    assert sums.shape == (5, 10) and not sums.any()


# Batch shapes: a (..., K) batch gives (...) sums on every path; tests/test_fast_paths.py checks
# the bits of the sliced sum, here the shape it puts its flat rows back into.
def test_sliced_sum_of_a_three_axis_batch_has_the_batch_shape_and_numpys_values():
    from hapsplan.crlb import _sum_last_axis

    rng = np.random.default_rng(7)
    a = rng.normal(size=(5, 300, 4))  # 1,500 rows of 4: the sliced path
    np.testing.assert_array_equal(_sum_last_axis(a), a.sum(axis=-1))
    assert _sum_last_axis(a).shape == (5, 300)


def test_fisher_sums_of_candidates_by_receivers_by_links_has_their_shape():
    rng = np.random.default_rng(8)
    u = rng.normal(size=(3, 200, 6, 3))
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    w = rng.uniform(0.01, 1.0, size=(3, 200, 6))
    s = fisher_sums(u, w)
    assert s.shape == (3, 200, 10)
    # the first sums by hand: sum psi, sum psi u_x, sum psi u_x u_y
    np.testing.assert_allclose(s[..., 0], w.sum(-1), rtol=1e-13)
    np.testing.assert_allclose(s[..., 1], (w * u[..., 0]).sum(-1), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(
        s[..., 7], (w * u[..., 0] * u[..., 1]).sum(-1), rtol=1e-12, atol=1e-14
    )


def test_fisher_terms_into_a_larger_buffer_fill_its_first_ten_rows_only():
    # docstring: with ``out`` the ten terms are written into out[0] ... out[9] and returned
    from hapsplan.crlb import fisher_terms

    rng = np.random.default_rng(11)
    ux, uy, uz = rng.normal(size=(3, 4, 5))
    w = rng.uniform(0.1, 1.0, size=(4, 5))
    out = np.full((12, 4, 5), 7.0)
    terms = fisher_terms(ux, uy, uz, w, out=out)
    assert len(terms) == 10
    hand = [w, w * ux, w * uy, w * uz, w * ux * ux, w * uy * uy, w * uz * uz]
    hand += [w * ux * uy, w * ux * uz, w * uy * uz]
    for got, row, ref in zip(terms, out[:10], hand, strict=True):
        assert np.shares_memory(got, row)
        np.testing.assert_allclose(got, ref, rtol=1e-15)
    assert (out[10:] == 7.0).all()
