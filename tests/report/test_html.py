"""report.html: self-contained, and readable from a JSON summary with unbounded values."""

from __future__ import annotations

import base64
import json
import re

from hapsplan import report, rundir


def test_report_html_is_self_contained(run):
    text = (run.dir / "report.html").read_text(encoding="utf-8")
    for needle in ("http://", "https://", "//cdn", 'src="http', "<script", "<link", "@import"):
        assert needle not in text, needle
    images = re.findall(r"<img\b[^>]*>", text)
    assert len(images) == len(report.FIGURES)
    for tag in images:
        src = re.search(r'src="([^"]*)"', tag).group(1)
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"
    assert 'href="view3d.html"' in text
    s = run.summary
    assert f"{s['satellite_only_mean_crlb_m']:.2f} m" in text
    assert f"{s['best']['mean_crlb_m']:.2f} m" in text
    assert s["outcome"] in text
    assert s["settings"]["epoch_utc"] in text
    for count in s["by_count"]:
        assert f'<td class="l">{count}</td>' in text


def test_report_from_json_summary_with_unbounded_values(run, tmp_path):
    summary = json.loads(json.dumps(rundir.json_ready(run.summary)))
    summary["satellite_only"]["worst_m"] = None
    summary["satellite_only"]["unobservable_receivers"] = 1
    summary["satellite_only_mean_crlb_m"] = None
    png = (run.dir / "fig_receivers_map.png").read_bytes()
    path = report.write_report_html(tmp_path / "report.html", summary, {"fig_receivers_map": png})
    text = path.read_text(encoding="utf-8")
    assert "unbounded" in text
    assert "http" not in text.replace("data:image/png", "")
