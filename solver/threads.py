"""Threads for the pure-numpy work of the core: one pool per thread count, kept for the process.

numpy's ufunc, einsum and linalg loops and the LP backends (Clarabel, HiGHS) release the GIL,
so batches of a few ten thousand points (kinematics, fast path) and repair windows run side by
side on the cores. Results never depend on the thread count: work is split into the same
chunks either way and put together in order.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

from solver.errors import OptionsError

T = TypeVar("T")
R = TypeVar("R")

_PREFIX = "vecomp-pool"
_POOLS: dict[int, ThreadPoolExecutor] = {}
_POOL_LOCK = threading.Lock()


def default_threads() -> int:
    """VECOMP_LP_THREADS, else min(4, CPUs). Read at each call, so a bad value is an
    OptionsError of the computation that asks, not of importing the package."""
    env = os.environ.get("VECOMP_LP_THREADS", "").strip()
    if env:
        try:
            return max(1, int(env))
        except ValueError:
            raise OptionsError(f"VECOMP_LP_THREADS must be an integer, got {env!r}") from None
    return max(1, min(4, os.cpu_count() or 1))


def thread_map(fn: Callable[[T], R], items: Iterable[T], threads: int | None = None) -> list[R]:
    """[fn(x) for x in items], in order, on up to `threads` threads (default_threads())."""
    todo = list(items)
    threads = default_threads() if threads is None else int(threads)
    # a pool thread that maps again runs its items itself: waiting on the pool it belongs to
    # could leave every pool thread waiting on work no thread is free to run
    if threads <= 1 or len(todo) <= 1 or threading.current_thread().name.startswith(_PREFIX):
        return [fn(x) for x in todo]
    with _POOL_LOCK:
        pool = _POOLS.get(threads)
        if pool is None:
            pool = _POOLS[threads] = ThreadPoolExecutor(threads, thread_name_prefix=_PREFIX)
    return list(pool.map(fn, todo))
