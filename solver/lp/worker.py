"""The worker process of `solver.lp.remote`: `python -m solver.lp.worker`.

Reads messages from stdin (8-byte little-endian length, then a pickle of a list of windows),
solves them with `remote.solve_tasks` and writes back ("ok", results, peak kB) or ("error",
description, peak kB) the same way, until its input closes. It says `remote.HELLO` once its
imports are done. The messages have the process's stdout to themselves: before anything is
imported, file descriptor 1 is moved aside for them and pointed at stderr, so that neither
print nor a C library writing to fd 1 can break the stream.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import sys
from typing import Any, BinaryIO


def _peak_kb() -> int:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
    except OSError:
        pass
    import resource

    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)


def _read(stream: BinaryIO, size: int) -> bytes | None:
    data = stream.read(size)
    return data if len(data) == size else None


def serve(inp: BinaryIO, out: BinaryIO) -> int:
    """The message loop; returns 0 when the input closes."""
    import solver.lp.driver  # noqa: F401  (imports done before the hello, not on a window)
    from solver.lp.remote import _LEN, HELLO, solve_tasks

    with contextlib.suppress(ImportError):
        import clarabel  # noqa: F401  (the first window would pay for it otherwise)
    out.write(HELLO)
    out.flush()
    while True:
        head = _read(inp, _LEN.size)
        if head is None:
            return 0
        body = _read(inp, _LEN.unpack(head)[0])
        if body is None:
            return 0
        msg: tuple[str, Any, int]
        try:
            msg = ("ok", solve_tasks(pickle.loads(body)), _peak_kb())
        except Exception as exc:  # the caller solves these windows itself, and reports
            msg = ("error", f"{type(exc).__name__}: {exc}", _peak_kb())
        payload = pickle.dumps(msg, protocol=pickle.HIGHEST_PROTOCOL)
        out.write(_LEN.pack(len(payload)))
        out.write(payload)
        out.flush()


def main() -> int:
    sys.stdout.flush()
    proto = os.dup(1)
    os.dup2(2, 1)  # whatever writes to fd 1 from now on goes to stderr
    sys.stdout = sys.stderr
    with os.fdopen(proto, "wb") as out:
        return serve(sys.stdin.buffer, out)


if __name__ == "__main__":
    sys.exit(main())
