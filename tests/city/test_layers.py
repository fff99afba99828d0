"""The city package's imports go one way: loaders below the model, the model below the rest."""

from __future__ import annotations

import grimp
import pytest

LOADERS = [
    "errors",
    "records",
    "units",
    "heights",
    "lonlat",
    "files",
    "extrude",
    "shadow",
    "geojson",
    "osm",
    "mesh",
    "mitsuba",
    "wall_street",
]


@pytest.fixture(scope="module")
def graph() -> grimp.ImportGraph:
    return grimp.build_graph("hapsplan")


@pytest.mark.parametrize("name", LOADERS)
def test_loaders_never_reach_the_model(graph, name):
    chain = graph.find_shortest_chain(
        importer=f"hapsplan.city.{name}", imported="hapsplan.city.model"
    )
    assert chain is None, chain


def test_city_stands_only_on_the_physics_below_it(graph):
    city_modules = {m for m in graph.modules if m.startswith("hapsplan.city.")}
    assert {f"hapsplan.city.{n}" for n in LOADERS} | {"hapsplan.city.model"} <= city_modules
    outside = {
        imported
        for m in city_modules
        for imported in graph.find_modules_directly_imported_by(m)
        if not imported.startswith("hapsplan.city")
    }
    assert outside == {"hapsplan.constants", "hapsplan.geodesy", "hapsplan.visibility"}
    assert not graph.chain_exists(
        importer="hapsplan.visibility", imported="hapsplan.city", as_packages=True
    )
