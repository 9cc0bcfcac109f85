"""Handing freed heap memory back to the system between the phases of a long compensation.

A million-point program frees hundreds of MB of numpy temporaries between its phases (parsing,
the fast path, each repair round). glibc keeps much of that in its heap (below the mmap
threshold, or in the arenas of the worker threads), so the resident size only ever grows;
`malloc_trim(0)` returns the free pages (measured at 10^6 lines: peak 1.49 -> 1.36 GB, no
measurable time). Elsewhere (no glibc) this does nothing.

It also turns off numpy's transparent-huge-page advice (`small_pages`, at import). Where the
system's THP mode is `madvise`, numpy asks for huge pages for every array of 4 MB or more; a
compensation allocates and frees such temporaries thousands of times, and each new huge page
is compacted and zeroed by the kernel on first touch (perf at 10^6 lines: `clear_page_erms`
10.6 % of all CPU, 4.8 s of system time). With 4 kB pages the same run took 15.4-15.5 s
instead of 17.4-17.7 s, 2.2-2.4 s of system time, the same peak. numpy's own switch,
NUMPY_MADVISE_HUGEPAGE, set in the environment, is respected.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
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


def small_pages() -> bool:
    """Stop numpy advising huge pages for new arrays (see the module docstring), unless
    NUMPY_MADVISE_HUGEPAGE says otherwise; whether it was turned off. Process-wide, as the
    environment variable is: it changes speed only, never a value."""
    if os.environ.get("NUMPY_MADVISE_HUGEPAGE", "").strip():
        return False
    try:
        from numpy._core import multiarray  # numpy >= 2
    except ImportError:  # numpy 1.x
        from numpy.core import multiarray  # type: ignore[no-redef]
    setter = getattr(multiarray, "_set_madvise_hugepage", None)
    if setter is None:  # a numpy without the switch: nothing to turn off
        return False
    setter(False)
    return True


small_pages()
