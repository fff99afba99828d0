"""Safe XML: entity expansion is refused by every XML loader."""

from __future__ import annotations

import numpy as np
import pytest

from hapsplan.city import City, CityError

ORIGIN = np.array([40.7066, -74.0098, 0.0])


BILLION_LAUGHS = """<?xml version="1.0"?>
<!DOCTYPE lolz [
 <!ENTITY lol "lol">
 <!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">
 <!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">
]>
<{root}><node id="1" lat="0" lon="&lol3;"/></{root}>
"""


@pytest.mark.parametrize("loader,root", [("osm", "osm"), ("mitsuba", "scene")])
def test_xml_entity_expansion_is_rejected(tmp_path, loader, root, one_sentence):
    path = tmp_path / f"attack.{'osm' if loader == 'osm' else 'xml'}"
    path.write_text(BILLION_LAUGHS.format(root=root))
    with pytest.raises(CityError, match="forbidden XML") as exc:
        if loader == "osm":
            City.from_osm(path)
        else:
            City.from_mitsuba(path, ORIGIN)
    one_sentence(exc, path.name)
