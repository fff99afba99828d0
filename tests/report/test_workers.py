"""The figure workers' helper: forked from a warm worker, it draws beside it.

The sharing between the run's process and its workers is tested with the run outputs
(``test_outputs.py``); here, the helper: which figures each lane takes, what happens when
the helper ends or fails, when it may be forked, and a whole run's figures drawn by a
worker and its helper in a fresh interpreter; then how long the run waits for a warm
worker, and that the workers end when their run is killed.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from multiprocessing.connection import Pipe
from pathlib import Path

import pytest

from hapsplan import report
from hapsplan.report import workers

linux_only = pytest.mark.skipif(
    not sys.platform.startswith("linux"), reason="the helper is forked on Linux only"
)

#: The order in which a run's share hands the figures over: those drawn from the scenario
#: first (``FigureShare.order``), the early receivers map already drawn.
STEMS = [
    "fig_crlb_maps",
    "fig_skyplot",
    "fig_haps_plan",
    "fig_count_over_generations",
    "fig_crlb_by_count_over_generations",
    "fig_crlb_by_count_final",
]


def _fake_helper(monkeypatch, reply: str) -> list[str]:
    """A helper served by a thread of this process: the figures it is sent are recorded
    and answered as ``reply`` says: ``"draw"`` (at once), ``"fail"`` (a ValueError) or
    ``"end"`` (its end of the pipe closed after the first figure, as if it had died)."""
    worker_end, helper_end = Pipe()
    sent: list[str] = []

    def serve() -> None:
        while True:
            try:
                _, stem, _, _ = helper_end.recv()
            except EOFError:
                return
            sent.append(stem)
            if reply == "end":
                helper_end.close()
                return
            if reply == "fail":
                helper_end.send((False, ValueError(f"cannot draw {stem}")))
            else:
                helper_end.send((True, (["by the helper"], stem.encode())))

    threading.Thread(target=serve, daemon=True).start()
    monkeypatch.setitem(workers._STATE, "helper", worker_end)
    monkeypatch.setitem(workers._STATE, "helper_pid", 12345)
    return sent


def _slow_worker(monkeypatch) -> list[str]:
    """The worker's own drawing replaced by a stand-in that takes 50 ms a figure (so that
    the helper, which answers at once, takes several); returns what it drew."""
    drawn: list[str] = []

    def render(run_dir, stem, formats, write):
        drawn.append(stem)
        time.sleep(0.05)
        return ["by the worker"], stem.encode()

    monkeypatch.setattr(workers, "_render", render)
    return drawn


def test_the_worker_takes_from_the_front_and_its_helper_from_the_back_without_rays(monkeypatch):
    sent = _fake_helper(monkeypatch, "draw")
    drawn = _slow_worker(monkeypatch)
    out = workers._render_many("run", STEMS, ("png",), True)
    assert list(out) == STEMS  # every figure once, in the order asked for
    assert sorted(drawn + sent) == sorted(STEMS)
    assert sent and not set(sent) & workers.RAY_CASTING_FIGURES  # rays: the worker's own
    assert workers.RAY_CASTING_FIGURES <= set(drawn)
    assert drawn == [s for s in STEMS if s in drawn]  # from the front
    assert sent == [s for s in reversed(STEMS) if s in sent]  # from the back
    for stem, (paths, png) in out.items():
        assert png == stem.encode()
        assert paths == (["by the helper"] if stem in sent else ["by the worker"])


def test_a_helper_that_ends_leaves_its_figure_and_the_rest_to_the_worker(monkeypatch):
    sent = _fake_helper(monkeypatch, "end")
    drawn = _slow_worker(monkeypatch)
    out = workers._render_many("run", STEMS, ("png",), True)
    assert len(sent) == 1 and sorted(drawn) == sorted(STEMS)
    assert list(out) == STEMS and all(p == ["by the worker"] for p, _ in out.values())
    assert "helper" not in workers._STATE and "helper_pid" not in workers._STATE


def test_a_helper_that_fails_stops_the_batch_with_its_error(monkeypatch):
    sent = _fake_helper(monkeypatch, "fail")
    drawn = _slow_worker(monkeypatch)
    with pytest.raises(ValueError, match="cannot draw fig_crlb_by_count_final"):
        workers._render_many("run", STEMS, ("png",), True)
    assert sent == ["fig_crlb_by_count_final"]
    assert len(drawn) < len(STEMS) - 1  # the worker stopped taking figures too


def test_a_worker_without_a_helper_draws_every_figure_itself(monkeypatch):
    monkeypatch.delitem(workers._STATE, "helper", raising=False)
    drawn = _slow_worker(monkeypatch)
    assert list(workers._render_many("run", STEMS, ("png",), True)) == STEMS
    assert drawn == STEMS


def test_no_helper_is_forked_from_a_process_with_a_second_thread(monkeypatch):
    """A fork copies one thread: with a second running (a native one counts as well),
    what it holds could be left locked in the copy, so no helper is forked."""
    monkeypatch.delitem(workers._STATE, "helper", raising=False)
    stop = threading.Event()
    thread = threading.Thread(target=stop.wait, daemon=True)
    thread.start()
    try:
        assert workers._native_threads() >= 2
        workers._fork_helper()
    finally:
        stop.set()
        thread.join()
    assert "helper" not in workers._STATE


def test_only_a_single_worker_has_a_helper():
    from hapsplan.config import RunConfig

    config = RunConfig()
    for n, asked, expected in ((1, None, True), (1, False, False), (2, None, False)):
        pool = workers.FigureWorkers(None, n, config, helper=asked)
        try:
            assert pool.helper is expected
        finally:
            pool.close(terminate=True)


_WITH_HELPER = """
import json, os, sys, time
from pathlib import Path
import hapsplan.report.workers as w

w.HELPER_WAIT_S = 300.0  # a slow machine still hands every figure to the worker
folder = Path(sys.argv[1])
pool = w.FigureWorkers(folder, 1)
assert pool.ready(timeout=300)  # its imports: the run's process now waits for it

from hapsplan import report, rundir
from hapsplan.config import load_config
from hapsplan.scenario import Scenario

config = load_config(folder / "config.toml")
scenario = Scenario.from_config(config)
summary = rundir.read_summary(folder / "summary.json")
written = report.write_all(
    folder, scenario=scenario, summary=summary, config=config, workers=pool
)
early = pool._early["fig_receivers_map"].result()
helper_alive = os.path.exists(f"/proc/{early.helper_pid}")
pool.close()
deadline = time.monotonic() + 60
def gone(pid):
    try:
        return open(f"/proc/{pid}/stat").read().split(")")[-1].split()[0] in "ZX"
    except OSError:
        return True
while not gone(early.helper_pid) and time.monotonic() < deadline:
    time.sleep(0.05)
print(json.dumps({
    "lanes": early.lanes,
    "matplotlib": "matplotlib" in sys.modules,
    "helper_alive": helper_alive,
    "helper_gone": gone(early.helper_pid),
    "written": [p.name for p in written],
}))
"""


@linux_only
def test_a_worker_and_its_helper_draw_a_run_as_one_process_does(run, tmp_path):
    """In a fresh interpreter (as ``hapsplan run``), the worker forks its helper; once the
    worker has its imports the run's process leaves every figure to the two of them and
    never imports matplotlib; the helper ends with its worker; and each figure is pixel for
    pixel the one a single process draws from the same folder (``report.regenerate``)."""
    names = ("config.toml", "history.csv", "summary.json")
    for folder in (tmp_path / "pair", tmp_path / "one"):
        folder.mkdir()
        for name in names:
            (folder / name).write_bytes((run.dir / name).read_bytes())
    proc = subprocess.run(
        [sys.executable, "-c", _WITH_HELPER, str(tmp_path / "pair")],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    seen = json.loads(proc.stdout.strip().splitlines()[-1])
    assert seen["lanes"] == 2 and seen["helper_alive"] and seen["helper_gone"]
    assert not seen["matplotlib"], "the run's process drew a figure itself"
    report.regenerate(tmp_path / "one")
    pngs = sorted(p.name for p in (tmp_path / "pair").glob("fig_*.png"))
    assert pngs == sorted(f"{s}.png" for s in report.FIGURES)
    assert set(pngs) <= set(seen["written"])
    for name in pngs:
        pair = (tmp_path / "pair" / name).read_bytes()
        assert pair == (tmp_path / "one" / name).read_bytes(), name
    assert not list(Path(tmp_path / "pair").glob(".*.tmp"))


def test_the_run_waits_once_for_a_warm_worker_that_does_not_take_the_figures(monkeypatch, tmp_path):
    """A worker that has its imports but never becomes ready (stopped, say) is waited for
    once, :data:`HELPER_WAIT_S`; then the run's process draws every figure, from the back."""
    from concurrent.futures import Future
    from types import SimpleNamespace

    monkeypatch.setattr(workers, "HELPER_WAIT_S", 0.3)
    never = Future()
    pool = SimpleNamespace(
        helper=True,
        ready=lambda timeout=0.0: True,
        n_workers=1,
        early_formats=("png",),
        _early={"fig_receivers_map": never},
        _started=[],
        _claimed=[],
        _folder=lambda: str(tmp_path),
    )
    share = workers.FigureShare(pool, ["fig_receivers_map", *STEMS], ("png",), True)
    t0 = time.perf_counter()
    mine = []
    while (stem := share.take()) is not None:
        mine.append(stem)
    waited = time.perf_counter() - t0
    assert mine == share.order[::-1]
    assert 0.3 <= waited < 0.9  # one wait, not one a figure
    assert share.wait() == {}


_KILLED = """
import os, signal, sys
from pathlib import Path
import hapsplan.report.workers as w

pool = w.FigureWorkers(Path(sys.argv[1]), 1, helper=sys.argv[2] == "helper")
early = pool._early["fig_receivers_map"].result(timeout=300)
print(*pool._pool._processes, early.helper_pid or "", flush=True)
os.kill(os.getpid(), signal.SIGKILL)  # as a run killed from outside: no clean-up at all
"""


def _ended(pid: int) -> bool:
    """Whether process ``pid`` has ended (gone, or a zombie waiting to be reaped)."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as f:
            return f.read().rsplit(")", 1)[1].split()[0] in ("Z", "X")
    except OSError:
        return True


@linux_only
@pytest.mark.parametrize("helper", ["helper", "no helper"])
def test_the_workers_end_when_the_run_is_killed(run, tmp_path, helper):
    """A run killed by SIGKILL tells its pool nothing: its worker (and the worker's helper)
    notice that their parent has gone and end, rather than wait for tasks for ever."""
    (tmp_path / "config.toml").write_bytes((run.dir / "config.toml").read_bytes())
    out = tmp_path / "pids.txt"
    with out.open("w") as stdout:  # a file: workers left behind would hold a pipe open
        code = subprocess.run(
            [sys.executable, "-c", _KILLED, str(tmp_path), helper],
            stdout=stdout,
            stderr=subprocess.DEVNULL,
            timeout=600,
        ).returncode
    assert code == -9
    pids = [int(p) for p in out.read_text().split()]
    assert len(pids) == (2 if helper == "helper" else 1)
    deadline = time.monotonic() + 30
    while not all(_ended(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = [p for p in pids if not _ended(p)]
    for pid in left:  # not to leave them to the next tests
        os.kill(pid, signal.SIGKILL)
    assert not left, f"left behind: {left}"
