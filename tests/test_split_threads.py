"""How :func:`hapsplan.visibility.split_over_threads` cuts a batch into chunks.

The LOS results do not depend on the chunking (``tests/test_visibility.py`` compares thread
counts); these tests pin what the docstring promises about the chunks themselves: one call
over the whole range when the batch stays on the calling thread, otherwise the requested
number of non-empty, contiguous chunks that cover the range exactly once, and a nested split
inside a chunk that stays on its thread. They hold whichever thread runs a chunk, so they
do not depend on the pool's helper threads having started.
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from hapsplan import visibility as vis
from hapsplan.visibility import split_over_threads


def _chunks(n: int, threads: int, **kw) -> list[slice]:
    """The slices ``work`` is called with, in the order the calls start."""
    calls: list[slice] = []
    lock = threading.Lock()

    def work(s: slice) -> None:
        with lock:
            calls.append(s)

    split_over_threads(n, threads, work, **kw)
    return calls


def _cover(n: int, calls: list[slice]) -> np.ndarray:
    """How often each index of ``range(n)`` is in one of the calls' slices."""
    hits = np.zeros(n, dtype=np.int64)
    for s in calls:
        hits[s] += 1
    return hits


@pytest.mark.parametrize(("n", "threads", "n_chunks"), [(10, 1, None), (10, 1, 4), (1, 2, None)])
def test_a_batch_on_one_thread_is_one_call_over_the_whole_range(n, threads, n_chunks):
    # one thread, or a single item (n_chunks is capped at n): the calling thread does it all
    calls = _chunks(n, threads, n_chunks=n_chunks)
    assert len(calls) == 1
    np.testing.assert_array_equal(np.arange(n)[calls[0]], np.arange(n))


@pytest.mark.parametrize("n_chunks", [2, 3, 4])
def test_a_split_makes_the_requested_non_empty_chunks_covering_the_range_once(n_chunks):
    calls = _chunks(10, 2, n_chunks=n_chunks)
    assert len(calls) == n_chunks
    assert all(len(range(10)[s]) > 0 for s in calls)
    assert (_cover(10, calls) == 1).all()


@pytest.mark.parametrize(("n", "expected"), [(40_000, 2), (200_000, 8)])
def test_default_chunks_are_four_per_thread_of_at_least_16384_items(n, expected):
    # docstring: about _CHUNKS_PER_THREAD (4) chunks per thread, each of at least
    # _MIN_CHUNK_RAYS (16,384) items: 40,000 items make 2 chunks on 2 threads, 200,000 make 8
    calls = _chunks(n, 2)
    assert len(calls) == expected
    assert min(len(range(n)[s]) for s in calls) >= 16_384
    assert (_cover(n, calls) == 1).all()


def test_a_split_inside_a_chunk_stays_on_that_chunks_thread():
    # docstring: "Inside work a nested split ... runs on the calling thread"
    outcome: list[bool] = []
    lock = threading.Lock()

    def work(s: slice) -> None:
        me = threading.get_ident()
        ran_on: list[int] = []
        split_over_threads(10, 2, lambda t: ran_on.append(threading.get_ident()), n_chunks=4)
        with lock:
            outcome.append(ran_on == [me])  # one call, on this chunk's thread

    split_over_threads(4, 2, work, n_chunks=4)
    assert outcome == [True] * 4
    # once the outer split is over, a split from this thread is cut into chunks again
    assert len(_chunks(10, 2, n_chunks=4)) == 4


def test_a_single_item_split_leaves_a_nested_split_free_to_use_threads():
    # one item is run directly, not as a chunk, so a split inside it is cut into chunks
    inner: list[int] = []

    def work(s: slice) -> None:
        inner.append(len(_chunks(10, 2, n_chunks=4)))

    split_over_threads(1, 2, work)
    assert inner == [4]


def test_a_split_from_a_new_thread_is_cut_into_chunks():
    # a thread that never ran a chunk is not inside a split
    out: dict[str, object] = {}

    def run() -> None:
        try:
            out["calls"] = _chunks(10, 2, n_chunks=4)
        except Exception as exc:  # reported below, not lost in the thread
            out["error"] = exc

    t = threading.Thread(target=run)
    t.start()
    t.join(timeout=30)
    assert "error" not in out, out.get("error")
    calls = out["calls"]
    assert len(calls) == 4 and (_cover(10, calls) == 1).all()


def test_the_helper_pool_is_one_per_thread_count_reused_across_calls():
    pool = vis._pool(3)
    assert isinstance(pool, ThreadPoolExecutor)
    assert vis._pool(3) is pool
    assert vis._pool(2) is not pool
