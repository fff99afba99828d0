"""Prism extrusion of footprints (``hapsplan.city.extrude``): walls, roofs and the corners a
triangulator may add."""

from __future__ import annotations

import numpy as np
import pytest

shapely = pytest.importorskip("shapely")

from hapsplan.city.extrude import extrude_prisms  # noqa: E402


def _area_up(vertices, faces):
    """Signed area of each triangle projected on the ground (positive: normal up)."""
    p = vertices[faces]
    return 0.5 * (
        (p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1])
        - (p[:, 1, 1] - p[:, 0, 1]) * (p[:, 2, 0] - p[:, 0, 0])
    )


def test_a_corner_the_triangulation_adds_becomes_a_roof_vertex(monkeypatch):
    """GEOS's constrained Delaunay triangulation uses the ring vertices only, but a corner
    that is none of them (a Steiner point) is added at its prism's roof height, and the roof
    it belongs to still covers the footprint with upward normals."""
    squares = [shapely.box(0.0, 0.0, 1.0, 1.0), shapely.box(2.0, 0.0, 3.0, 1.0)]
    base, height = np.array([0.0, 1.0]), np.array([5.0, 7.0])
    true_tris = shapely.constrained_delaunay_triangles(np.asarray(squares, dtype=object))
    corners = [(2.0, 0.0), (3.0, 0.0), (3.0, 1.0), (2.0, 1.0)]
    centre = (2.5, 0.5)
    # the second square as a fan about its centre, two of the four triangles clockwise
    fan = [
        shapely.Polygon([centre, a, b] if i % 2 else [centre, b, a])
        for i, (a, b) in enumerate(zip(corners, corners[1:] + corners[:1], strict=True))
    ]
    fake = np.array([true_tris[0], shapely.GeometryCollection(fan)], dtype=object)
    monkeypatch.setattr(shapely, "constrained_delaunay_triangles", lambda polys: fake)
    vertices, faces = extrude_prisms(squares, base, height)
    k = 8  # ring vertices, each with a bottom and a top copy
    walls, roofs = faces[: 2 * k], faces[2 * k :]
    assert len(roofs) == 2 + 4
    extra = vertices[2 * k :]
    np.testing.assert_array_equal(extra, np.tile([2.5, 0.5, 8.0], (4, 1)))  # one per use
    fan_roofs = roofs[2:]
    assert np.all((fan_roofs >= 2 * k).sum(axis=1) == 1)  # each fan triangle: the centre
    assert np.all(vertices[fan_roofs][..., 2] == 8.0)  # at base + height of its prism
    assert np.all(vertices[roofs[:2]][..., 2] == 5.0)
    area = _area_up(vertices, roofs)
    assert np.all(area > 0.0) and area.sum() == pytest.approx(2.0)
    assert walls.max() < 2 * k


def test_no_footprints_give_an_empty_mesh():
    vertices, faces = extrude_prisms([], [], [])
    assert vertices.shape == (0, 3) and faces.shape == (0, 3)
    assert faces.dtype == np.int64
