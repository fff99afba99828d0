"""Start-up imports: the command line loads no heavy library before a command needs it."""

from __future__ import annotations

import subprocess
import sys

HEAVY = ("scipy", "matplotlib", "plotly", "dask", "distributed", "pymoo", "trimesh", "embreex")


def test_importing_the_cli_and_reading_a_config_loads_no_heavy_library():
    code = (
        "import sys\n"
        "import hapsplan.cli\n"
        "from hapsplan.config import RunConfig\n"
        "RunConfig()\n"
        f"loaded = sorted(m for m in {HEAVY!r} if m in sys.modules)\n"
        "print(','.join(loaded))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"imported at start-up: {out.stdout.strip()}"
