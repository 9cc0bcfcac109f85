"""release_free_memory gives the heap's free pages back (glibc's malloc_trim)."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from solver.memory import release_free_memory


def _rss_kb() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise AssertionError("no VmRSS")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc and glibc: Linux only")
def test_freed_heap_pages_go_back_to_the_system() -> None:
    # 120 MB in 64 KB blocks (below glibc's mmap threshold: they come from the heap), then all
    # freed but the last one, which pins the heap's top: the free pages stay resident until
    # they are trimmed
    blocks = [np.ones(8192) for _ in range(1920)]
    last = blocks[-1]
    del blocks
    before = _rss_kb()
    assert release_free_memory()
    after = _rss_kb()
    assert before - after > 60_000, (before, after)
    assert last.sum() == 8192.0


def test_small_computations_are_not_trimmed() -> None:
    from solver.memory import TRIM_MIN_POINTS

    assert not release_free_memory(TRIM_MIN_POINTS - 1)
    assert release_free_memory(TRIM_MIN_POINTS) == sys.platform.startswith("linux")


def _hugepage_advice_after_import(env_value: str | None) -> str:
    """numpy's huge-page switch (as its setter reports the previous value) once solver.memory
    is imported in a fresh interpreter with NUMPY_MADVISE_HUGEPAGE = env_value (None: unset)."""
    import os
    import subprocess

    env = {k: v for k, v in os.environ.items() if k != "NUMPY_MADVISE_HUGEPAGE"}
    if env_value is not None:
        env["NUMPY_MADVISE_HUGEPAGE"] = env_value
    code = (
        "import solver.memory\n"
        "try:\n    from numpy._core import multiarray\n"
        "except ImportError:\n    from numpy.core import multiarray\n"
        "print(multiarray._set_madvise_hugepage(False))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True, timeout=120)  # fmt: skip
    return out.stdout.strip()


def test_importing_the_core_turns_numpys_huge_page_advice_off() -> None:
    # numpy on a kernel >= 4.6 starts with it on; the core's import turns it off
    assert _hugepage_advice_after_import(None) == "False"


def test_an_explicit_numpy_setting_is_respected() -> None:
    assert _hugepage_advice_after_import("1") == "True"
