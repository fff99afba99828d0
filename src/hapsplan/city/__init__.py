"""3D city models: buildings as one triangle mesh in a local ENU frame.

Layout (one module per concept; the loaders sit below the model and never import it):

============================  ================================================================
module                        concept
============================  ================================================================
:mod:`.model`                 :class:`City`: mesh, footprints, origin, LOS, ``from_*``
:mod:`.records`               :class:`LoadReport`, and the loader results
                              :class:`FootprintSet` (2.5D) and :class:`MeshScene` (triangles)
:mod:`.extrude`               footprints to prisms (:func:`extrude_prisms`)
:mod:`.shadow`                footprints of a general mesh (its vertical shadow)
:mod:`.geojson`               GeoJSON footprints (:func:`load_geojson`)
:mod:`.osm`                   OpenStreetMap XML (:func:`load_osm`)
:mod:`.cityjson`              CityJSON 1.x LoD1/LoD2 models (:func:`load_cityjson`)
:mod:`.mesh`                  PLY/OBJ/STL/glTF meshes (:func:`load_mesh`)
:mod:`.mitsuba`               Mitsuba 3 / Sionna RT scenes (:func:`load_mitsuba`)
:mod:`.wall_street`           the embedded Lower Manhattan model (:func:`load_wall_street`)
:mod:`.itu_p1410`             ITU-R P.1410 synthetic cities (:func:`load_itu_p1410`)
:mod:`.units`                 length tags (:func:`parse_length_m`)
:mod:`.heights`               the height chain: tag, storeys, default (:class:`HeightRule`)
:mod:`.lonlat`                lon/lat footprints: area test, to ENU
:mod:`.files`                 file checks, safe XML, origin checks
:mod:`.errors`                :class:`CityError`
============================  ================================================================

A new format is a new module with a ``load_<format>`` function returning one of the two
records, and a one-line ``City.from_<format>`` in :mod:`.model`.
"""

from hapsplan.city.cityjson import is_cityjson, load_cityjson
from hapsplan.city.errors import CityError
from hapsplan.city.extrude import extrude_prisms
from hapsplan.city.geojson import load_geojson
from hapsplan.city.heights import DEFAULT_HEIGHT_M, DEFAULT_LEVELS_BY_TYPE, HeightRule
from hapsplan.city.itu_p1410 import ENVIRONMENTS as ITU_P1410_ENVIRONMENTS
from hapsplan.city.itu_p1410 import load_itu_p1410
from hapsplan.city.mesh import load_mesh
from hapsplan.city.mitsuba import load_mitsuba
from hapsplan.city.model import City
from hapsplan.city.osm import load_osm
from hapsplan.city.records import LOAD_WARNING_SHARE, FootprintSet, LoadReport, MeshScene
from hapsplan.city.units import METRES_PER_LEVEL_M, parse_length_m
from hapsplan.city.wall_street import WALL_STREET_GEOJSON, load_wall_street

__all__ = [
    "CityError",
    "LoadReport",
    "FootprintSet",
    "MeshScene",
    "City",
    "extrude_prisms",
    "parse_length_m",
    "load_geojson",
    "load_osm",
    "load_cityjson",
    "is_cityjson",
    "load_mesh",
    "load_mitsuba",
    "load_wall_street",
    "load_itu_p1410",
    "ITU_P1410_ENVIRONMENTS",
    "METRES_PER_LEVEL_M",
    "DEFAULT_HEIGHT_M",
    "DEFAULT_LEVELS_BY_TYPE",
    "HeightRule",
    "LOAD_WARNING_SHARE",
    "WALL_STREET_GEOJSON",
]
