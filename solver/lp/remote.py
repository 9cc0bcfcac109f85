"""Repair windows in worker processes, beside the caller's own.

A window's Python (building and checking its stages, Clarabel's constructor) holds the GIL for
about half of its time, so two threads solve a repair round only 1.2-1.45x faster than one. A
worker process has its own interpreter: with one worker and the caller on two cores, the first
repair round of a 10^6-line program went from 8.4-9.5 s to 5.0-6.6 s (docs/performance.md).

Each window travels with its own data (`local_window`): its points' rows, targets, ranks and
bounds, the rules of the steps that touch it and its two frozen neighbours. That is the same
problem, solved by the same `driver._solve_window`, so a result does not depend on where it was
solved (tested bit for bit). A sender thread keeps PIPELINE messages in flight, so the worker
never waits while the caller builds and sends the next one, and messages shrink towards the end
of a round, so that the caller and the worker finish together.

The worker is a fresh interpreter (`python -m solver.lp.worker`) talking over its stdin /
stdout, not a fork: forking a process that has other threads (a server's) can leave a lock that
one of them held locked forever in the child. It is started early (`start`: when a program is
large, or at service startup), so that its imports (~0.75 s) overlap other work; a round uses
it only once it is ready and only if no other round holds it. Any failure of a worker (it died,
it raised, it answered something else) makes the caller solve those windows itself, which is
what decides, errors included.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import pickle
import queue
import select
import struct
import subprocess
import sys
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from solver.errors import OptionsError
from solver.lp.direction import StepRules
from solver.lp.window import PathData, PointsResult
from solver.threads import default_threads

HELLO = b"vecomp-lp-worker 1\n"
_LEN = struct.Struct("<Q")
# Rounds with fewer window points than this stay on threads: shipping and the worker's
# answer cost more than they save on a handful of small windows.
REMOTE_MIN_POINTS = 5000
# Windows per message: big enough that the pipe's round trips do not count, small enough that
# the caller and the worker finish together (a face pass is ~25 ms, a small window ~3 ms).
BATCH_POINTS = 2000
# ... and at most this many windows, or a sixth of the round's windows still queued: the queue
# runs largest first, so its end is small windows (~2 ms each, 5x a face pass's time per point),
# and 2,000 points of them, twice in flight, kept the caller waiting ~0.3 s for the worker at
# the end of a 10^6-line program's first round.
BATCH_WINDOWS = 48
# Messages in flight per worker: the next batch waits in the worker's input while it solves
# one, so it never idles while the caller builds, pickles and sends (one at a time left the
# worker idle ~16 % of a 10^6-line program's first repair round).
PIPELINE = 2


def default_processes() -> int:
    """VECOMP_LP_PROCESSES (0 = none), else 1 where the core may use two threads or more
    (`default_threads()`: VECOMP_LP_THREADS=1 asks for one core, and gets no worker)."""
    env = os.environ.get("VECOMP_LP_PROCESSES", "").strip()
    if env:
        try:
            value = int(env)
        except ValueError:
            raise OptionsError(f"VECOMP_LP_PROCESSES must be an integer, got {env!r}") from None
        if value < 0:
            raise OptionsError(f"VECOMP_LP_PROCESSES must be >= 0, got {value}")
        return value
    return 1 if default_threads() >= 2 else 0


def local_window(
    data: PathData, delta: np.ndarray, a: int, b: int
) -> tuple[PathData, np.ndarray, int, int]:
    """Window [a, b) of the path as a problem of its own: (data, delta, a', b').

    The points a-1 .. b (the frozen neighbours where they exist) become 0 .. b'-a'+..., with
    copies of every array the window's solve reads (rows, targets, ranks, bounds; the rules of
    the steps between them; the corrections of all of them, of which only the neighbours' are
    read). Solving window [a', b') of it is solving window [a, b) of the path.
    """
    N = delta.shape[0]
    lo = a - 1 if a > 0 else a
    hi = b + 1 if b < N else b
    pts = np.arange(lo, hi)
    E = np.asarray(data.E[pts])
    target = np.asarray(data.target[pts])
    rules = StepRules(
        sign=data.rules.sign[lo : hi - 1].copy(),
        const=data.rules.const[lo : hi - 1].copy(),
        hold=data.rules.hold[lo : hi - 1].copy(),
    )
    local = PathData(
        A=data.A[lo:hi].copy(), b=data.b[lo:hi].copy(), S=data.S, w=data.w,
        lower=data.lower[lo:hi].copy(), upper=data.upper[lo:hi].copy(),
        E=E, target=target, rank=data.rank[lo:hi].copy(), rules=rules, tau=data.tau,
    )  # fmt: skip
    return local, delta[lo:hi].copy(), a - lo, b - lo


@dataclass
class _Task:
    """One window, shipped: its local problem and the backend."""

    data: PathData
    delta: np.ndarray
    a: int
    b: int
    backend: str


def solve_tasks(tasks: Sequence[_Task]) -> list[PointsResult | None]:
    """What the worker does with a message (and the caller, with a batch it takes back)."""
    from solver.lp.driver import _solve_window

    return [_solve_window(t.data, t.delta, t.backend, t.a, t.b) for t in tasks]


class Worker:
    """One worker process and its pipes; used by one round at a time (`_acquire`)."""

    def __init__(self) -> None:
        root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        env = dict(os.environ)
        # the same package as the caller's, one thread, and no workers of its own
        env["PYTHONPATH"] = os.pathsep.join([root] + [p for p in [env.get("PYTHONPATH")] if p])
        env["VECOMP_LP_THREADS"] = "1"
        env["VECOMP_LP_PROCESSES"] = "0"
        # nor BLAS threads: it solves on one core, and starting OpenBLAS's pools (numpy's and
        # scipy's) cost ~0.2 s of CPU at each start, beside the caller's first phases
        for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
            env[name] = "1"
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "solver.lp.worker"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
            env=env, close_fds=True,
        )  # fmt: skip
        self.ready = False
        self.broken = False
        self.peak_rss_kb = 0

    def poll_ready(self) -> bool:
        """Whether the worker has said hello (without waiting for it)."""
        if self.ready or self.broken:
            return self.ready
        assert self.proc.stdout is not None
        if self.proc.poll() is not None:
            self.broken = True
            return False
        try:
            readable, _, _ = select.select([self.proc.stdout], [], [], 0)
        except (OSError, ValueError):  # no select on pipes (Windows): no worker
            self.close()
            return False
        if readable:
            line = self.proc.stdout.readline()
            if line == HELLO:
                self.ready = True
            else:
                self.close()
        return self.ready

    def call(self, tasks: Sequence[_Task]) -> list[PointsResult | None]:
        """Solve tasks in the worker; raises on any failure (the worker is then closed)."""
        self.send(tasks)
        return self.receive()

    def send(self, tasks: Sequence[_Task]) -> None:
        """Send a message of tasks (answered in order by `receive`); on any failure the worker
        is killed (not closed: another thread may be reading its answers) and this raises."""
        assert self.proc.stdin is not None
        try:
            payload = pickle.dumps(list(tasks), protocol=pickle.HIGHEST_PROTOCOL)
            self.proc.stdin.write(_LEN.pack(len(payload)))
            self.proc.stdin.write(payload)
            self.proc.stdin.flush()
        except BaseException:
            self.kill()
            raise

    def kill(self) -> None:
        """Mark the worker broken and end its process (its pipes stay open until `close`)."""
        self.broken = True
        self.ready = False
        with contextlib.suppress(OSError):
            self.proc.kill()

    def receive(self) -> list[PointsResult | None]:
        """The answer to the oldest message sent; raises on any failure (the worker is then
        closed)."""
        assert self.proc.stdout is not None
        try:
            head = self.proc.stdout.read(_LEN.size)
            if len(head) != _LEN.size:
                raise EOFError("the worker closed its output")
            (size,) = _LEN.unpack(head)
            body = self.proc.stdout.read(size)
            if len(body) != size:
                raise EOFError("the worker's answer was cut")
            status, results, peak = pickle.loads(body)
        except BaseException:
            self.kill()  # first: a sender blocked on its input then gets a broken pipe
            self.close()
            raise
        if status != "ok":
            self.kill()
            self.close()
            raise RuntimeError(f"the worker failed: {results}")
        self.peak_rss_kb = max(self.peak_rss_kb, int(peak))
        out: list[PointsResult | None] = results
        return out

    def close(self) -> None:
        self.broken = True
        self.ready = False
        for pipe in (self.proc.stdin, self.proc.stdout):
            try:
                if pipe is not None:
                    pipe.close()
            except OSError:
                pass
        try:
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


_WORKERS: list[Worker] = []
_BUSY: set[int] = set()
_LOCK = threading.Lock()


def start(processes: int | None = None) -> int:
    """Start the worker processes (up to `processes`, default `default_processes()`) if they are
    not running; returns at once. Returns how many are running or starting."""
    want = default_processes() if processes is None else int(processes)
    with _LOCK:
        _WORKERS[:] = [w for w in _WORKERS if not w.broken]
        while len(_WORKERS) < want:
            try:
                _WORKERS.append(Worker())
            except OSError:
                break
        return len(_WORKERS)


# Programs of this many points or more start the workers when their compensation begins (the
# 10^5-line bench program's repair takes ~1 s: what a worker saves there is about what its
# start costs the other core).
START_POINTS = 200_000


def start_for(points: int) -> None:
    """`start()` when a computation of this many points is about to begin."""
    if points >= START_POINTS:
        start()


def stop() -> None:
    """Close every worker (they exit when their input closes)."""
    with _LOCK:
        workers = list(_WORKERS)
        _WORKERS.clear()
        _BUSY.clear()
    for w in workers:
        w.close()


atexit.register(stop)


def _acquire() -> list[Worker]:
    with _LOCK:
        free = [w for w in _WORKERS if id(w) not in _BUSY and not w.broken]
        ready = [w for w in free if w.poll_ready()]
        _BUSY.update(id(w) for w in ready)
        return ready


def _release(workers: Sequence[Worker]) -> None:
    with _LOCK:
        for w in workers:
            _BUSY.discard(id(w))


def map_windows(
    windows: list[tuple[int, int]],
    threads: int,
    data: PathData,
    delta: np.ndarray,
    backend: str,
    local_map: Callable[..., list[Any]],
) -> list[PointsResult | None]:
    """`driver._solve_window` over the windows of a round (of the path `data`, `delta`), in
    order, with the ready workers taking a share of them.

    The windows are taken largest first from one queue, by the caller (`local_map` on
    `threads` minus one per worker threads, at least one; a window at a time) and by one
    thread per worker, which ships batches of about BATCH_POINTS points; a batch a worker
    fails on is solved by that thread itself. Without a ready worker, or for a round of fewer
    than REMOTE_MIN_POINTS points, this is local_map over the windows on `threads` threads.
    """
    from solver.lp.driver import _solve_window

    def fn(ab: tuple[int, int]) -> PointsResult | None:
        return _solve_window(data, delta, backend, ab[0], ab[1])

    total = sum(b - a for a, b in windows)
    workers = _acquire() if total >= REMOTE_MIN_POINTS and len(windows) > 1 else []
    if not workers:
        return local_map(fn, windows, threads)
    try:
        order = sorted(range(len(windows)), key=lambda i: windows[i][0] - windows[i][1])
        results: list[PointsResult | None] = [None] * len(windows)
        lock = threading.Lock()
        nxt = [0]

        def take(points: int, most: int | None = None) -> list[int]:
            """The next windows of the queue, up to `points` points and, with `most`, up to
            that many windows or a sixth of those left (at least one)."""
            with lock:
                got: list[int] = []
                size = 0
                cap = len(order) if most is None else min(most, (len(order) - nxt[0]) // 6)
                while nxt[0] < len(order) and (not got or (size < points and len(got) < cap)):
                    i = order[nxt[0]]
                    got.append(i)
                    size += windows[i][1] - windows[i][0]
                    nxt[0] += 1
                return got

        errors: list[BaseException] = []

        def stop_queue() -> None:
            with lock:
                nxt[0] = len(order)

        def ship(w: Worker) -> None:
            """Feed worker w: a sender thread takes, builds and sends up to PIPELINE batches
            ahead; this thread reads the answers in order. A batch the worker did not answer
            (it died, it raised, it was not sent) is solved here instead."""
            sent: queue.SimpleQueue[tuple[list[int], list[_Task], bool] | None] = (
                queue.SimpleQueue()
            )
            slots = threading.Semaphore(PIPELINE)

            def sender() -> None:
                try:
                    while True:
                        slots.acquire()
                        batch = take(BATCH_POINTS, BATCH_WINDOWS)
                        if not batch:
                            return
                        tasks = [_Task(*local_window(data, delta, *windows[i]), backend)
                                 for i in batch]  # fmt: skip
                        ok = False
                        if not w.broken:
                            try:
                                w.send(tasks)
                                ok = True
                            except Exception:  # killed: its batches are solved here
                                pass
                        sent.put((batch, tasks, ok))
                except BaseException as exc:  # raised by the caller once every thread is done
                    errors.append(exc)
                    stop_queue()
                finally:
                    sent.put(None)

            feeder = threading.Thread(target=sender, daemon=True)
            feeder.start()
            try:
                while (item := sent.get()) is not None:
                    batch, tasks, ok = item
                    answer = None
                    if ok and not w.broken:
                        try:
                            got = w.receive()
                            if len(got) == len(batch):
                                answer = got
                            else:
                                w.kill()
                        except Exception:  # the worker is closed; this thread goes on alone
                            pass
                    if answer is None:
                        answer = solve_tasks(tasks)
                    for i, r in zip(batch, answer, strict=True):
                        results[i] = r
                    slots.release()
            except BaseException as exc:  # raised by the caller once every thread is done
                errors.append(exc)
                stop_queue()
                w.kill()  # a sender blocked on the worker's input gets a broken pipe
                for _ in range(PIPELINE):
                    slots.release()
                while sent.get() is not None:  # until the sender is done
                    slots.release()
            feeder.join()
            if w.broken:
                w.close()

        helpers = [threading.Thread(target=ship, args=(w,), daemon=True) for w in workers]
        for t in helpers:
            t.start()

        def own(_: int) -> None:
            while True:
                got = take(1)
                if not got:
                    return
                results[got[0]] = fn(windows[got[0]])

        try:
            # each worker takes a core: the caller keeps the rest (at least one thread; on
            # two cores, two threads beside a worker made the 10^6-line run 19.6 s, not 17-18)
            mine = max(1, threads - len(workers))
            local_map(own, range(mine), mine)
        except BaseException as exc:  # let the helpers finish before raising
            errors.append(exc)
            stop_queue()
        for t in helpers:
            t.join()
        if errors:
            raise errors[0]
        return results
    finally:
        _release(workers)
