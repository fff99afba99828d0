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


def test_the_cli_reads_and_validates_a_config_file_without_numpy(tmp_path):
    """Start-up (``import hapsplan.cli`` and a configuration file read, as the start-up
    benchmark measures it) loads no numpy: numpy comes with a run's scenario."""
    cfg = tmp_path / "c.toml"
    cfg.write_text("[output]\nfigures = false\n[optimizer]\nseed = 3\n", encoding="utf-8")
    code = (
        "import sys\n"
        "import hapsplan.cli\n"
        "from hapsplan.config import load_config\n"
        f"config = load_config({str(cfg)!r})\n"
        "assert config.optimizer.seed == 3 and not config.output.figures\n"
        "hapsplan.cli.build_parser().parse_args(['evaluate', '--haps', '40.7,-74.0,20000'])\n"
        f"heavy = {(*HEAVY, 'numpy', 'shapely', 'pyproj')!r}\n"
        "print(','.join(sorted(m for m in heavy if m in sys.modules)))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"imported at start-up: {out.stdout.strip()}"


def test_a_run_imports_its_modules_once_with_the_collector_paused_then_frozen():
    """``hapsplan run`` imports the run's modules with the garbage collector paused and freezes
    them once per process, leaving the collector as the caller had it."""
    code = (
        "import gc, sys\n"
        "import hapsplan.cli as cli\n"
        "for enabled in (False, True):\n"
        "    cli._import_run_modules.cache_clear()\n"
        "    gc.unfreeze()\n"
        "    (gc.enable if enabled else gc.disable)()\n"
        "    runner = cli._import_run_modules()\n"
        "    assert gc.isenabled() is enabled, enabled\n"
        "    frozen = gc.get_freeze_count()\n"
        "    assert frozen > 1000 and runner is sys.modules['hapsplan.runner'], frozen\n"
        "    assert 'hapsplan.scenario' in sys.modules and 'hapsplan.optimize' in sys.modules\n"
        "    gc.unfreeze()\n"
        "    assert cli._import_run_modules() is runner and gc.get_freeze_count() == 0\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr
