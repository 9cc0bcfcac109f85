"""Repair windows in worker processes: the same results as on the caller, whatever happens."""

from __future__ import annotations

import io
import pickle
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from bench.generate import program_text
from solver import api
from solver.errors import OptionsError, SolverError
from solver.lp import driver, remote, worker
from solver.lp.window import PointsResult

DEMO = "demo-wCBXbZYt"


@pytest.fixture(scope="module")
def machine() -> Any:
    return api.load_machine(api.bundled_machines()[DEMO])


@pytest.fixture(scope="module")
def rounds(machine: Any) -> list[tuple[Any, np.ndarray, str, list[tuple[int, int]]]]:
    """The repair rounds of the bench program (face passes, small windows), as solved."""
    seen: list[tuple[Any, np.ndarray, str, list[tuple[int, int]]]] = []
    real = remote.map_windows

    def spy(windows, threads, data, delta, backend, local_map):  # type: ignore[no-untyped-def]
        seen.append((data, delta.copy(), backend, list(windows)))
        return real(windows, threads, data, delta, backend, local_map)

    mp = pytest.MonkeyPatch()
    mp.setattr(remote, "map_windows", spy)
    try:
        api.compensate_program(program_text(7000), machine, "optimized",
                               options=api.CompensateOptions(include_points=False))  # fmt: skip
    finally:
        mp.undo()
    assert any(b - a >= 400 for _, _, _, w in seen for a, b in w)  # a face pass is among them
    return seen


def _started(n: int) -> list[remote.Worker]:
    remote.stop()
    assert remote.start(n) == n
    deadline = time.monotonic() + 60
    for w in remote._WORKERS:
        while not w.poll_ready():
            assert not w.broken, "the worker did not start"
            assert time.monotonic() < deadline, "the worker did not say hello within 60 s"
            time.sleep(0.02)
    return list(remote._WORKERS)


@pytest.fixture
def one_worker() -> Iterator[remote.Worker]:
    yield _started(1)[0]
    remote.stop()


def _same(x: PointsResult | None, y: PointsResult | None) -> bool:
    if x is None or y is None:
        return x is None and y is None
    arrays = [(x.d, y.d), (x.phase1, y.phase1)]
    return x.kind == y.kind and all(
        (p is None and q is None) or (p is not None and q is not None and np.array_equal(p, q))
        for p, q in arrays
    )


def _tasks(data: Any, delta: np.ndarray, backend: str, windows: list[tuple[int, int]]
           ) -> list[remote._Task]:  # fmt: skip
    return [remote._Task(*remote.local_window(data, delta, a, b), backend) for a, b in windows]


def test_a_local_window_is_the_same_problem(rounds: list[Any]) -> None:
    n = 0
    for data, delta, backend, windows in rounds:
        for (a, b), task in zip(windows, _tasks(data, delta, backend, windows), strict=True):
            here = driver._solve_window(data, delta, backend, a, b)
            local = remote.solve_tasks([task])[0]
            assert _same(here, local), (a, b)
            n += 1
    assert n >= 10


def test_local_window_carries_the_frozen_neighbours(rounds: list[Any]) -> None:
    data, delta, _, windows = rounds[0]
    N = delta.shape[0]
    for a, b in windows:
        local, d, a2, b2 = remote.local_window(data, delta, a, b)
        assert b2 - a2 == b - a
        assert d.shape[0] == (b - a) + (a > 0) + (b < N)
        if a > 0:
            assert np.array_equal(d[a2 - 1], delta[a - 1])
        if b < N:
            assert np.array_equal(d[b2], delta[b])
        assert local.rules.sign.shape[0] == d.shape[0] - 1
        assert np.array_equal(np.asarray(local.E)[a2:b2], data.E[np.arange(a, b)])


def test_the_worker_solves_as_the_caller(rounds: list[Any], one_worker: remote.Worker) -> None:
    data, delta, backend, windows = rounds[0]
    tasks = _tasks(data, delta, backend, windows)
    there = one_worker.call(tasks)
    here = remote.solve_tasks(tasks)
    assert len(there) == len(here) == len(windows)
    assert all(_same(x, y) for x, y in zip(there, here, strict=True))
    assert one_worker.peak_rss_kb > 10_000  # it reports its peak (kB), a Python's at least


def _compensated(machine: Any) -> str:
    r = api.compensate_program(program_text(7000), machine, "optimized",
                               options=api.CompensateOptions(include_points=False))  # fmt: skip
    return r.program


@pytest.mark.parametrize("processes", [1, 2])
def test_the_whole_program_is_the_same_with_workers(
    machine: Any, processes: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    workers = _started(processes)
    monkeypatch.setattr(remote, "REMOTE_MIN_POINTS", 0)
    monkeypatch.setattr(remote, "BATCH_POINTS", 300)  # several messages per round
    calls: dict[int, int] = {}
    real = remote.Worker.send

    def counted(self: remote.Worker, tasks: Any) -> None:
        calls[id(self)] = calls.get(id(self), 0) + len(tasks)
        real(self, tasks)

    monkeypatch.setattr(remote.Worker, "send", counted)
    try:
        with_workers = _compensated(machine)
    finally:
        remote.stop()
    assert set(calls) == {id(w) for w in workers}  # every worker took windows
    assert with_workers == _compensated(machine)


def test_a_worker_that_dies_leaves_the_caller_to_finish(
    rounds: list[Any], one_worker: remote.Worker, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(remote, "REMOTE_MIN_POINTS", 0)
    data, delta, backend, windows = max(rounds, key=lambda r: len(r[3]))
    fn = lambda ab: driver._solve_window(data, delta, backend, ab[0], ab[1])  # noqa: E731
    expected = [fn(ab) for ab in windows]
    one_worker.proc.kill()
    one_worker.proc.wait()
    got = remote.map_windows(windows, 2, data, delta, backend, driver._map_windows)
    assert all(_same(x, y) for x, y in zip(got, expected, strict=True))
    assert one_worker.broken
    assert remote.start(1) == 1  # a broken worker is replaced by the next start
    assert remote._WORKERS[0] is not one_worker


def test_an_error_after_a_worker_failure_reaches_the_caller(
    rounds: list[Any], one_worker: remote.Worker, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(remote, "REMOTE_MIN_POINTS", 0)
    data, delta, backend, windows = max(rounds, key=lambda r: len(r[3]))

    def fails(self: remote.Worker) -> Any:
        self.kill()
        self.close()
        raise RuntimeError("garbled answer")

    def solver_fails(tasks: Any) -> Any:
        raise SolverError("backend failed")

    monkeypatch.setattr(remote.Worker, "receive", fails)
    monkeypatch.setattr(remote, "solve_tasks", solver_fails)
    with pytest.raises(SolverError, match="backend failed"):
        remote.map_windows(windows, 2, data, delta, backend, driver._map_windows)
    assert not remote._BUSY  # released for the next round


def test_small_rounds_and_no_workers_stay_local(rounds: list[Any]) -> None:
    remote.stop()
    data, delta, backend, windows = rounds[0]
    seen = []

    def local_map(fn: Any, items: Any, threads: int) -> list[Any]:
        seen.append(threads)
        return [fn(x) for x in items]

    got = remote.map_windows(windows, 3, data, delta, backend, local_map)
    assert seen == [3] and len(got) == len(windows)


def test_processes_setting(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("VECOMP_LP_PROCESSES", raising=False)
    monkeypatch.setenv("VECOMP_LP_THREADS", "1")  # one core asked for: no worker beside it
    assert remote.default_processes() == 0
    monkeypatch.setenv("VECOMP_LP_THREADS", "2")
    assert remote.default_processes() == 1
    monkeypatch.setenv("VECOMP_LP_PROCESSES", "0")
    assert remote.default_processes() == 0
    monkeypatch.setenv("VECOMP_LP_PROCESSES", "2")
    assert remote.default_processes() == 2
    for bad in ("two", "-1"):
        monkeypatch.setenv("VECOMP_LP_PROCESSES", bad)
        with pytest.raises(OptionsError, match="VECOMP_LP_PROCESSES"):
            remote.default_processes()


def _frame(obj: Any) -> bytes:
    payload = pickle.dumps(obj)
    return remote._LEN.pack(len(payload)) + payload


def _answers(out: bytes) -> list[Any]:
    assert out.startswith(remote.HELLO)
    rest, got = out[len(remote.HELLO) :], []
    while rest:
        (size,) = remote._LEN.unpack(rest[: remote._LEN.size])
        got.append(pickle.loads(rest[remote._LEN.size : remote._LEN.size + size]))
        rest = rest[remote._LEN.size + size :]
    return got


def test_worker_loop_answers_and_survives_bad_messages(rounds: list[Any]) -> None:
    data, delta, backend, windows = rounds[0]
    tasks = _tasks(data, delta, backend, windows[:2])
    bad = remote._LEN.pack(5) + b"junk!"
    inp = io.BytesIO(_frame(tasks) + bad + _frame(tasks) + remote._LEN.pack(99) + b"cut")
    out = io.BytesIO()
    assert worker.serve(inp, out) == 0  # a cut message ends the loop like a closed input
    first, second, third = _answers(out.getvalue())
    assert first[0] == "ok" and all(
        _same(x, y) for x, y in zip(first[1], remote.solve_tasks(tasks), strict=True)
    )
    assert second[0] == "error" and "UnpicklingError" in second[1]
    assert third[0] == "ok"


def test_nothing_but_messages_reach_the_workers_stdout() -> None:
    # print and C-level writes to fd 1 inside the worker go to stderr, not into the stream
    code = (
        "import os, sys\n"
        "import solver.lp.remote as r\n"
        "def noisy(tasks):\n"
        "    print('noise from print', flush=True)\n"
        "    os.write(1, b'noise from fd 1\\n')\n"
        "    return []\n"
        "r.solve_tasks = noisy\n"
        "import solver.lp.worker as w\n"
        "sys.exit(w.main())\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], input=_frame([]), capture_output=True, timeout=120
    )
    assert done.returncode == 0
    (answer,) = _answers(done.stdout)
    assert answer[0] == "ok" and answer[1] == []
    assert b"noise from print" in done.stderr and b"noise from fd 1" in done.stderr


def test_concurrent_programs_share_one_worker_safely(
    machine: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    # two compensations at once (a server's requests): one round holds the worker, the other
    # runs on the caller's threads; both give the program computed alone
    from concurrent.futures import ThreadPoolExecutor

    remote.stop()
    alone = _compensated(machine)
    _started(1)
    monkeypatch.setattr(remote, "REMOTE_MIN_POINTS", 0)
    monkeypatch.setattr(remote, "BATCH_POINTS", 300)
    shared: list[int] = []
    real = remote.map_windows

    def counted(*args: Any) -> Any:
        shared.append(len(remote._BUSY))  # (which round got the worker depends on timing)
        return real(*args)

    monkeypatch.setattr(remote, "map_windows", counted)
    try:
        with ThreadPoolExecutor(2) as pool:
            outs = list(pool.map(lambda _: _compensated(machine), range(2)))
    finally:
        remote.stop()
    assert outs == [alone, alone]
    assert len(shared) >= 4 and not remote._BUSY  # both programs' rounds ran, all released


def _largest_round(rounds: list[Any]) -> tuple[Any, np.ndarray, str, list[tuple[int, int]]]:
    return max(rounds, key=lambda r: len(r[3]))


def _late_caller(fn: Any, items: Any, threads: int) -> list[Any]:
    """The caller's own share, begun half a second late: the worker's sender takes its first
    batches first, whatever the timing (else the caller may take all of a small round)."""
    time.sleep(0.5)
    out: list[Any] = driver._map_windows(fn, items, threads)
    return out


def test_batches_are_pipelined_to_the_worker(
    rounds: list[Any], one_worker: remote.Worker, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The next batch is sent before the answer to the one before is read (the worker never
    waits for the caller to build one), answers are read in order, and the round's results are
    the caller's."""
    monkeypatch.setattr(remote, "REMOTE_MIN_POINTS", 0)
    monkeypatch.setattr(remote, "BATCH_POINTS", 50)  # many messages
    data, delta, backend, windows = _largest_round(rounds)
    expected = [driver._solve_window(data, delta, backend, a, b) for a, b in windows]
    events: list[str] = []
    send, receive = remote.Worker.send, remote.Worker.receive
    second_sent = threading.Event()
    waited: list[bool] = []

    def sending(self: remote.Worker, tasks: Any) -> None:
        events.append("send")
        send(self, tasks)
        if events.count("send") == 2:
            second_sent.set()

    def receiving(self: remote.Worker) -> Any:
        if not waited:  # the first answer is read only once the next batch is on its way
            waited.append(second_sent.wait(timeout=30))
        events.append("receive")
        return receive(self)

    monkeypatch.setattr(remote.Worker, "send", sending)
    monkeypatch.setattr(remote.Worker, "receive", receiving)
    got = remote.map_windows(windows, 2, data, delta, backend, _late_caller)
    assert all(_same(x, y) for x, y in zip(got, expected, strict=True))
    assert events.count("send") == events.count("receive") >= 2
    assert waited == [True] and events[:2] == ["send", "send"]  # two in flight
    in_flight = np.cumsum([1 if e == "send" else -1 for e in events])
    assert in_flight.min() >= 0 and in_flight.max() <= remote.PIPELINE
    assert not one_worker.broken


@pytest.mark.parametrize("failure", ["dies", "short answer"])
def test_a_worker_failing_with_batches_in_flight_leaves_them_to_the_caller(
    rounds: list[Any], one_worker: remote.Worker, monkeypatch: pytest.MonkeyPatch, failure: str
) -> None:
    """After its first answer the worker dies (or answers a batch with too few results): the
    batch being answered and the one already sent are solved by the caller, and every result
    is the same as without a worker."""
    monkeypatch.setattr(remote, "REMOTE_MIN_POINTS", 0)
    monkeypatch.setattr(remote, "BATCH_POINTS", 50)
    data, delta, backend, windows = _largest_round(rounds)
    expected = [driver._solve_window(data, delta, backend, a, b) for a, b in windows]
    receive = remote.Worker.receive
    answers = [0]

    def flaky(self: remote.Worker) -> Any:
        answers[0] += 1
        if answers[0] == 2:
            if failure == "dies":
                self.proc.kill()
                self.proc.wait()
            else:
                return receive(self)[:-1]
        return receive(self)

    monkeypatch.setattr(remote.Worker, "receive", flaky)
    got = remote.map_windows(windows, 2, data, delta, backend, _late_caller)
    assert all(_same(x, y) for x, y in zip(got, expected, strict=True))
    assert answers[0] == 2  # no answer read from a broken worker
    assert one_worker.broken and not remote._BUSY


def test_messages_shrink_towards_the_end_of_a_round(
    rounds: list[Any], one_worker: remote.Worker, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A message holds at most BATCH_WINDOWS windows and at most a sixth of those still queued
    (so that the caller and the worker finish together), whatever BATCH_POINTS allows."""
    monkeypatch.setattr(remote, "REMOTE_MIN_POINTS", 0)
    monkeypatch.setattr(remote, "BATCH_POINTS", 10**9)
    monkeypatch.setattr(remote, "BATCH_WINDOWS", 8)
    data, delta, backend, _ = _largest_round(rounds)
    N = delta.shape[0]
    windows = [(a, a + 10) for a in range(20, N - 20, 60)]  # many small ones, apart
    assert len(windows) >= 30
    expected = [driver._solve_window(data, delta, backend, a, b) for a, b in windows]
    sizes: list[int] = []
    send = remote.Worker.send

    def sending(self: remote.Worker, tasks: Any) -> None:
        sizes.append(len(tasks))
        send(self, tasks)

    monkeypatch.setattr(remote.Worker, "send", sending)
    got = remote.map_windows(windows, 2, data, delta, backend, _late_caller)
    assert all(_same(x, y) for x, y in zip(got, expected, strict=True))
    assert max(sizes) == 8 and min(sizes) == 1 and sizes[-1] == 1


def test_the_worker_starts_with_one_thread_of_each_kind(monkeypatch: pytest.MonkeyPatch) -> None:
    """One LP thread, no workers of its own, and no BLAS thread pools (one core each)."""
    import subprocess

    seen: dict[str, str] = {}

    class Fake:
        def __init__(self, *args: object, env: dict[str, str], **kwargs: object) -> None:
            seen.update(env)

    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "4")
    monkeypatch.setattr(subprocess, "Popen", Fake)
    remote.Worker()
    assert seen["VECOMP_LP_THREADS"] == "1" and seen["VECOMP_LP_PROCESSES"] == "0"
    assert seen["OPENBLAS_NUM_THREADS"] == "1" and seen["OMP_NUM_THREADS"] == "1"
