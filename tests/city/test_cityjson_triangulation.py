"""Triangulation of CityJSON's planar surfaces (``hapsplan.city.cityjson._triangulate``):
winding about the surface normal at any size, holes of three vertices, rings repaired after a
self-intersection (their new corners lifted back onto the plane), and surfaces that give no
triangle."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("shapely")

from hapsplan.city.cityjson import _triangulate  # noqa: E402

ORIGIN = np.array([10.0, 20.0, 30.0])
EX = np.array([1.0, 0.0, 1.0]) / np.sqrt(2.0)  # a tilted plane: u along EX, v along EY
EY = np.array([0.0, 1.0, 0.0])
NORMAL = np.cross(EX, EY)


def _embed(uv):
    uv = np.asarray(uv, dtype=float)
    return ORIGIN + uv[:, :1] * EX + uv[:, 1:2] * EY


def _normals(tris):
    return np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])


@pytest.mark.parametrize("size_m", [0.05, 0.4, 30.0])
def test_triangles_wind_like_their_surface_at_any_size(size_m):
    """A rectangle of a few centimetres to tens of metres, counter-clockwise about its
    normal in a tilted plane: every triangle's normal points the same way, and they cover
    the rectangle."""
    uv = size_m * np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.75], [0.0, 0.75]])
    xyz = _embed(uv)
    tris, surface, n_bad = _triangulate([[[0, 1, 2, 3]]], xyz)
    assert n_bad == 0 and surface.tolist() == [0, 0]
    normals = _normals(tris)
    assert np.all(normals @ NORMAL > 0.0)
    assert 0.5 * np.linalg.norm(normals, axis=1).sum() == pytest.approx(0.75 * size_m**2)
    # every corner is a file vertex, exactly
    assert all(any(np.array_equal(p, v) for v in xyz) for p in tris.reshape(-1, 3))


def test_a_hole_of_three_vertices_is_left_open():
    uv = [[0, 0], [10, 0], [10, 10], [0, 10], [2, 2], [5, 2], [2, 6]]  # hole: 6 m^2
    xyz = _embed(uv)
    tris, _, n_bad = _triangulate([[[0, 1, 2, 3], [4, 6, 5]]], xyz)
    assert n_bad == 0
    assert 0.5 * np.linalg.norm(_normals(tris), axis=1).sum() == pytest.approx(100.0 - 6.0)
    centroid = _embed([[3.0, 10.0 / 3.0]])[0]
    on_plane = [(t - ORIGIN) @ np.column_stack([EX, EY]) for t in tris]
    c_uv = (centroid - ORIGIN) @ np.column_stack([EX, EY])
    for t in on_plane:  # no triangle covers the hole's centroid
        e, r = np.roll(t, -1, axis=0) - t, c_uv - t
        d = e[:, 0] * r[:, 1] - e[:, 1] * r[:, 0]
        assert not (np.all(d > 0) or np.all(d < 0))


def test_a_self_intersecting_ring_is_repaired_and_its_crossing_lifted_onto_the_plane():
    """A bow-tie ring: A(0,0) B(4,0) C(0,3) D(6,3). Edges BC and DA cross at X = (2.4, 1.2),
    which is no file vertex; the repaired surface is the two lobes ABX (2.4 m^2) and XCD
    (5.4 m^2), their corner X lifted to ``origin + 2.4 e_u + 1.2 e_v`` of the plane, every
    triangle wound like the others."""
    xyz = _embed([[0, 0], [4, 0], [0, 3], [6, 3]])
    tris, surface, n_bad = _triangulate([[[0, 1, 2, 3]]], xyz)
    assert n_bad == 0 and set(surface.tolist()) == {0}
    x_3d = _embed([[2.4, 1.2]])[0]
    corners = tris.reshape(-1, 3)
    new = [p for p in corners if not any(np.array_equal(p, v) for v in xyz)]
    assert new and all(np.allclose(p, x_3d, atol=1e-9) for p in new)
    areas = 0.5 * np.linalg.norm(_normals(tris), axis=1)
    assert areas.sum() == pytest.approx(2.4 + 5.4)
    assert np.allclose((corners - ORIGIN) @ NORMAL, 0.0, atol=1e-9)  # in the plane
    signs = np.sign(_normals(tris) @ NORMAL)
    assert len(set(signs.tolist())) == 1


def test_surfaces_without_an_area_give_no_triangles_and_are_counted():
    xyz = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [2.0, 2.0, 2.0], [5.0, 0.0, 0.0]])
    tris, surface, n_bad = _triangulate([[[0, 1, 2]], [[0, 3]]], xyz)
    assert tris.shape == (0, 3, 3) and tris.dtype == np.float64
    assert surface.shape == (0,) and surface.dtype == np.int64
    assert n_bad == 2
