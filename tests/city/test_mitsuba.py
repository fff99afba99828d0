"""Mitsuba 3 scenes: shapes, transforms, defaults, ground, errors."""

from __future__ import annotations

import numpy as np
import pytest
from shapely import box

from hapsplan.city import City, CityError

ORIGIN = np.array([40.7066, -74.0098, 0.0])


MITSUBA = """<scene version="2.1.0">
  <default name="gx" value="0"/>
  <bsdf type="diffuse" id="mat-concrete"/>
  <shape type="ply" id="mesh-a">
    <string name="filename" value="meshes/a.ply"/>
    <ref id="mat-concrete" name="bsdf"/>
  </shape>
  <shape type="ply" id="mesh-b">
    <string name="filename" value="meshes/b.ply"/>
    <transform name="to_world">
      <rotate z="1" angle="90"/>
      <translate x="-50" y="$gx" z="0"/>
    </transform>
  </shape>
  <shape type="rectangle" id="Ground">
    <transform name="to_world"><scale value="200"/></transform>
  </shape>
  <shape type="sphere" id="lamp"/>
</scene>
"""


def test_mitsuba_scene(tmp_path, ray_sample):
    (tmp_path / "meshes").mkdir()
    # a: box 20 x 40 x 25 at x 10..30; b: box 10 (x) x 30 (y) x 60 centred at the origin,
    # rotated by 90 deg about z (-> 30 x 10) and moved 50 m west.
    a = City.from_footprints([box(10, -20, 30, 20)], [25.0], ORIGIN).to_trimesh()
    b = City.from_footprints([box(-5, -15, 5, 15)], [60.0], ORIGIN).to_trimesh()
    a.export(tmp_path / "meshes" / "a.ply")
    b.export(tmp_path / "meshes" / "b.ply")
    xml = tmp_path / "scene.xml"
    xml.write_text(MITSUBA)
    city = City.from_mitsuba(xml, ORIGIN)
    assert city.n_buildings == 2  # a and b; the ground rectangle is noted, not a building
    assert city.load_report.notes[0] == "1 ground/terrain shape(s) kept as ground"
    assert city.load_report.skipped == {"unsupported shape type 'sphere'": 1}
    ref = City.from_footprints([box(10, -20, 30, 20), box(-65, -5, -35, 5)], [25.0, 60.0], ORIGIN)
    # The ground rectangle (z = 0, 400 m square) is an occluder but not a footprint.
    assert len(city.footprints_enu_m) == 2
    assert city.footprint_union.area == pytest.approx(ref.footprint_union.area, rel=1e-6)
    np.testing.assert_allclose(city.bounds_enu_m, [[-200, -200, 0], [200, 200, 60]], atol=1e-6)
    rx, src = ray_sample(ref)
    np.testing.assert_array_equal(city.los_pairs(rx, src), ref.los_pairs(rx, src))
    # Rays going down hit the ground.
    assert not city.los_pairs([[0.0, -50.0, 1.5]], [[0.0, -60.0, -5.0]]).any()


def test_mitsuba_errors(tmp_path):
    xml = tmp_path / "scene.xml"
    xml.write_text(
        '<scene><shape type="ply"><string name="filename" value="nope.ply"/></shape></scene>'
    )
    with pytest.raises(CityError, match="does not exist") as exc:
        City.from_mitsuba(xml, ORIGIN)
    assert "nope.ply" in str(exc.value) and "scene.xml" in str(exc.value)
    xml.write_text('<scene><shape type="sphere"/></scene>')
    with pytest.raises(CityError, match="has no mesh shapes"):
        City.from_mitsuba(xml, ORIGIN)
    xml.write_text("<osm/>")
    with pytest.raises(CityError, match="is not a Mitsuba scene"):
        City.from_mitsuba(xml, ORIGIN)
