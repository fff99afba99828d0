"""view3d.html opens offline."""

from __future__ import annotations

import re


def test_view3d_is_offline(run):
    text = (run.dir / "view3d.html").read_text(encoding="utf-8")
    assert not re.search(r"<script[^>]*\bsrc\s*=", text), "a script is loaded from elsewhere"
    assert not re.search(r"<link\b", text)
    scripts = re.findall(r"<script[^>]*>(.*?)</script>", text, flags=re.S)
    library = [s for s in scripts if "plotly.js" in s and len(s) > 1_000_000]
    assert len(library) == 1, "the plotly library must be inline"
    # apart from the library's own code (its map tile defaults, licence comments), the page
    # names no URL at all
    rest = text.replace(library[0], "")
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", rest)
    assert "http://" not in rest and "https://" not in rest and "//cdn" not in rest
    assert "Mesh3d" in rest or "mesh3d" in rest
    assert "Feasible region" in rest
