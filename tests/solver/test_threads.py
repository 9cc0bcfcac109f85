"""The core's thread pool: order, thread counts, nested maps, bad settings."""

from __future__ import annotations

import threading

import pytest

from solver.errors import OptionsError
from solver.threads import default_threads, thread_map


@pytest.mark.parametrize("threads", [1, 2, 4])
def test_results_in_order_for_any_thread_count(threads: int) -> None:
    assert thread_map(lambda x: x * x, range(50), threads) == [x * x for x in range(50)]


def test_work_runs_on_several_threads() -> None:
    seen: set[str] = set()
    barrier = threading.Barrier(2, timeout=10)

    def one(_: int) -> None:
        seen.add(threading.current_thread().name)
        barrier.wait()  # both items in flight at once: two threads, or a BrokenBarrierError

    thread_map(one, range(2), 2)
    assert len(seen) == 2


@pytest.mark.timeout(60)
def test_a_map_inside_a_pool_thread_does_not_deadlock() -> None:
    """Every pool thread maps again: with nested work queued on the same pool and all its
    threads waiting, this would hang (pytest-timeout ends it)."""

    def outer(i: int) -> list[int]:
        return thread_map(lambda j: 10 * i + j, range(8), 2)

    got = thread_map(outer, range(6), 2)
    assert got == [[10 * i + j for j in range(8)] for i in range(6)]


def test_thread_count_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("VECOMP_LP_THREADS", "3")
    assert default_threads() == 3
    monkeypatch.setenv("VECOMP_LP_THREADS", "three")
    with pytest.raises(OptionsError, match="VECOMP_LP_THREADS"):
        default_threads()
