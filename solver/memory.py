"""Handing freed heap memory back to the system between the phases of a long compensation.

A million-point program frees hundreds of MB of numpy temporaries between its phases (parsing,
the fast path, each repair round). glibc keeps much of that in its heap (below the mmap
threshold, or in the arenas of the worker threads), so the resident size only ever grows;
`malloc_trim(0)` returns the free pages (measured at 10^6 lines: peak 1.49 -> 1.36 GB, no
measurable time). Elsewhere (no glibc) this does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys
from collections.abc import Callable

_trim: Callable[[int], int] | None = None
if sys.platform.startswith("linux"):
    try:
        _libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        _trim = getattr(_libc, "malloc_trim", None)
    except OSError:  # no C library to load: nothing to trim
        _trim = None


# Below this many points the heap stays small, and pages handed back are faulted in again by
# the next phase (3-4 % of the time at 10^5 points): no trim then.
TRIM_MIN_POINTS = 250_000


def release_free_memory(points: int | None = None) -> bool:
    """Return the heap's free pages to the system (for a computation on `points` points: only
    from TRIM_MIN_POINTS on; None: always); whether that was asked for."""
    if _trim is None or (points is not None and points < TRIM_MIN_POINTS):
        return False
    _trim(0)
    return True
