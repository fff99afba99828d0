"""Fixture files and RINEX text helpers shared by the orbit tests (independent of the parser)."""

from __future__ import annotations

import gzip
import math
import re
from pathlib import Path

from hapsplan.geodesy import lla_to_ecef

DATA = Path(__file__).resolve().parents[1] / "data" / "orbits"
YUMA = DATA / "almanac.yuma.week0149.405504.txt"
TLE_2022_GPS = DATA / "tle_2022-02-04_gps-ops.txt"
TLE_2022_GAL = DATA / "tle_2022-02-04_galileo.txt"
TLE_2022_BDS = DATA / "tle_2022-02-04_beidou.txt"
TLE_2022_GLO = DATA / "tle_2022-02-04_glo-ops.txt"
BRDC_2015 = DATA / "brdc2800_extract.15n"
ELKO_2018 = DATA / "ELKO00USA_extract_20180729.rnx.gz"

WALL_ST_LLA = (40.7060, -74.0090, 0.0)
WALL_ST_ECEF = lla_to_ecef(WALL_ST_LLA)

_V3_START = re.compile(r"^[A-Z][ 0-9]\d ")
_V2_START = re.compile(r"^[ \d]\d ")


def split_rinex(text: str) -> tuple[list[str], list[list[str]], bool]:
    """Header lines and record blocks, independently of the module's parser."""
    lines = text.splitlines()
    v3 = float(lines[0][:9]) >= 3
    end = next(k for k, ln in enumerate(lines) if "END OF HEADER" in ln)
    start = _V3_START if v3 else _V2_START
    blocks: list[list[str]] = []
    for ln in lines[end + 1 :]:
        if start.match(ln):
            blocks.append([ln])
        elif ln.strip():
            blocks[-1].append(ln)
    return lines[: end + 1], blocks, v3


def block_values(block: list[str], v3: bool) -> list[float]:
    """The numbers of a record block, clock line first (3 values), then 4 per line."""
    c0, c1 = (23, 4) if v3 else (22, 3)
    fields = [block[0][c0 + 19 * k : c0 + 19 * (k + 1)] for k in range(3)]
    for ln in block[1:]:
        fields += [ln[c1 + 19 * k : c1 + 19 * (k + 1)] for k in range(4)]
    return [float(f.replace("D", "E")) if f.strip() else math.nan for f in fields]


def block_id(block: list[str], v3: bool) -> str:
    """Satellite id of a record block (``"G01"``)."""
    return block[0][:3] if v3 else f"G{int(block[0][:2]):02d}"


def read(path: Path) -> str:
    """Text of a (possibly gzipped) file."""
    raw = path.read_bytes()
    return (gzip.decompress(raw) if raw[:2] == b"\x1f\x8b" else raw).decode()


def write_records(path: Path, header: list[str], blocks: list[list[str]]) -> Path:
    """A RINEX file of a header and some record blocks."""
    path.write_text("\n".join(header + [ln for b in blocks for ln in b]) + "\n")
    return path


#: A BeiDou GEO broadcast record (C01, 2019-05-09 01:00 BDT). Public BDS navigation data,
#: transcribed from a RINEX 3.04 record quoted in a public RINEX-parser test on GitHub.
C01_RECORD = """\
     3.04           N: GNSS NAV DATA    C: BDS              RINEX VERSION / TYPE
                                                            END OF HEADER
C01 2019 05 09 01 00 00 5.602736491710e-04 4.826539168334e-11 0.000000000000e+00
     1.000000000000e+00-6.211875000000e+02-3.925877814283e-09-2.167503995504e+00
    -2.036709338427e-05 2.164692850783e-04 2.449378371239e-07 6.493401098251e+03
     3.492000000000e+05-2.691522240639e-07-3.043904224429e+00-1.937150955200e-07
     9.950466975175e-02-9.062500000000e-01 1.703501283060e+00 4.950206195958e-09
     6.410981328820e-10 0.000000000000e+00 6.960000000000e+02 0.000000000000e+00
     2.000000000000e+00 0.000000000000e+00 1.420000000000e-08-1.040000000000e-08
     3.492000000000e+05 0.000000000000e+00
"""
