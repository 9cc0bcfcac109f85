"""Benchmarks of vecomp on million-line programs (issue 5): `make bench` / `python -m bench.run`.

For each size the program of `bench.generate` is written to the work folder and compensated with
the optimized strategy and every constraint on (the defaults), end to end (read the file, parse,
compensate, write the output file):

* in process: `solver.api.compensate_program`, with and without per-point records, in a fresh
  subprocess per run so that its peak resident memory (ru_maxrss) is that of the run; the time
  is split into parse / compensate / points / write by wrapping the functions the API calls;
* CLI: `vecomp compensate FILE --machine demo-wCBXbZYt -o OUT` (peak RSS from wait4);
* HTTP: POST /v1/compensate (JSON, include_points false) to a uvicorn server that the bench
  starts on 127.0.0.1 on a free port, one fresh server per size (peak RSS: its VmHWM);
  http-points: the same with include_points true, the API's default (a record per point).

The ratios are measured in one subprocess on the points of the smallest size: the optimized
compensation (`solver.compensation.compensate_points`) against (a) the floor of per-point linear
algebra, a vectorized numpy minimum-2-norm solve of the filtered equations F H J d = -F H t
(batched normal equations), and (b) the naive formulation, one cvxpy problem per point (min
weighted 1-norm s.t. the filtered equations and the bounds; the least-squares relaxation where
that is infeasible), timed on an evenly spaced sample and extrapolated to all points; the
optimized run and the sample alternate over the repeats and each gets its median.

Medians over the repeats (wall time; the CPU time of the in-process runs is shown too, since other
jobs on a shared 2-core machine inflate wall times); a run longer than --timeout is stopped and
reported as such (larger sizes of that path are then skipped). The repeats of the in-process,
points and CLI paths are interleaved over the sizes (1e4, 1e5, 1e6, 1e4, ...): this machine's
own speed drifts by up to 1.7x over the minutes one size's runs take, and the scaling target
compares sizes. The targets of issue 5 are checked at the end.

    python -m bench.run                              # 1e4, 1e5, 1e6 lines, every path
    python -m bench.run --sizes 10000 --paths inprocess --repeats 5
    python -m bench.run --quick                      # 2000 lines, one repeat (CI)
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import resource
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bench.generate import DRILLING_STYLES, probe_text, write_program

MACHINE = "demo-wCBXbZYt"
PATHS = ("inprocess", "points", "cli", "http", "http-points")
ROOT = Path(__file__).resolve().parent.parent

TARGET_1M_SECONDS = 10.0
TARGET_HTTP_OVERHEAD = 0.25
TARGET_PEAK_BYTES = 1.5e9
TARGET_SCALING = 11.0
TARGET_NAIVE_RATIO = 100.0


# ------------------------------------------------------------------------- workers (subprocess)
def _peak_rss_self() -> int:
    """Peak resident memory of this process, bytes."""
    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024


# The core's repair workers (solver.lp.remote) are child processes: their memory and CPU are
# the run's too. Peaks are added (an upper bound: they need not coincide).
def _children(pid: int) -> list[int]:
    """The direct children of process pid (Linux /proc)."""
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        pass
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            if int(stat.read_text().rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(stat.parent.name))
        except (OSError, ValueError, IndexError):
            continue
    return out


def _vm_hwm(pid: int) -> int:
    """Peak resident memory (VmHWM) of process pid, bytes; 0 when it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def _cpu_of(pid: int) -> float:
    """CPU time (user + system) process pid has used itself, s; 0 when it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class _Children:
    """Peaks and CPU of a process's children, sampled while it runs (they may exit before
    it does)."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.peak: dict[int, int] = {}
        self.cpu: dict[int, float] = {}

    def sample(self) -> None:
        for c in _children(self.pid):
            self.peak[c] = max(self.peak.get(c, 0), _vm_hwm(c))
            self.cpu[c] = max(self.cpu.get(c, 0.0), _cpu_of(c))

    def peak_bytes(self) -> int:
        return sum(self.peak.values())

    def cpu_seconds(self) -> float:
        return sum(self.cpu.values())


def _worker_inprocess(program: Path, output: Path, include_points: bool) -> dict[str, Any]:
    """One end-to-end in-process run, timed per phase."""
    t_import = time.perf_counter()
    import solver.api as api
    from solver.gcode import Program

    import_s = time.perf_counter() - t_import
    phases: dict[str, float] = {"parse": 0.0, "compensate": 0.0, "points": 0.0, "write": 0.0}

    def timed(name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            t = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                phases[name] += time.perf_counter() - t

        return wrapper

    # measurement only: the names compensate_program looks up at call time
    api.read_program = timed("parse", api.read_program)
    api.compensate_points = timed("compensate", api.compensate_points)
    api.point_results = timed("points", api.point_results)
    Program.write = timed("write", Program.write)  # type: ignore[method-assign]

    machine = api.load_machine(api.bundled_machines()[MACHINE])
    options = api.CompensateOptions(include_points=include_points)
    c0 = time.process_time()
    t0 = time.perf_counter()
    text = program.read_text()
    t1 = time.perf_counter()
    result = api.compensate_program(text, machine, "optimized", (), options)
    t2 = time.perf_counter()
    output.write_text(result.program)
    t3 = time.perf_counter()
    phases["read_file"] = t1 - t0
    phases["write_file"] = t3 - t2
    total = t3 - t0
    phases["other"] = total - sum(phases.values())
    workers = _Children(os.getpid())
    workers.sample()
    return {
        "seconds": total,
        "cpu_seconds": time.process_time() - c0 + workers.cpu_seconds(),
        "phases": phases,
        "import_seconds": import_s,
        "points": result.summary.points,
        "iterations": result.summary.iterations,
        "flags": dict(result.summary.flags),
        "records": len(result.points),
        "peak_rss": _peak_rss_self() + workers.peak_bytes(),
        "worker_peak_rss": workers.peak_bytes(),
        "worker_cpu_seconds": workers.cpu_seconds(),
    }


def _feasibility(program: Path) -> dict[str, Any]:
    """Whether the pipeline accepts the program at all (a short run at the smallest size)."""
    import solver.api as api
    from solver.errors import VecompError

    machine = api.load_machine(api.bundled_machines()[MACHINE])
    try:
        api.compensate_program(
            program.read_text(), machine, options=api.CompensateOptions(include_points=False)
        )
    except VecompError as exc:
        return {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
    return {"ok": True}


def _worker_ratios(program: Path, sample: int, repeats: int) -> dict[str, Any]:
    """Optimized compensation vs the numpy floor and vs cvxpy per point, on the same points."""
    import numpy as np

    import solver.api as api
    from solver.compensation import _bounds, _row_weights, make_settings
    from solver.gcode import ReadOptions, read_program
    from solver.kinematics import Kinematics
    from solver.operations import assign_processes
    from solver.relevance import to_feature_frame

    machine = api.load_machine(api.bundled_machines()[MACHINE])
    text = program.read_text()
    prog = read_program(text, machine.axis_names, ReadOptions())
    processes, index = assign_processes(
        prog.line, text.count("\n"), (), [(d.line, d.params) for d in prog.directives]
    )
    settings = make_settings(machine)
    commands = prog.positions
    n_pts = len(commands)

    def best(fn: Callable[[], Any], times: int) -> tuple[float, Any]:
        out: Any = None
        ts = []
        for _ in range(times):
            t = time.perf_counter()
            out = fn()
            ts.append(time.perf_counter() - t)
        return statistics.median(ts), out

    def optimized() -> Any:
        return api.compensate_points(machine, commands, processes, index, "optimized", settings)

    outcome = optimized()  # warm-up (imports, solver set-up), not timed

    # The filtered equations at the nominal commands: A d = b with A = F H J, b = -F H t.
    k = Kinematics(machine)
    q0 = k.to_internal(commands)
    relevant = np.stack([p.mask() for p in processes])[index] > 0
    special = [i for i, p in enumerate(processes) if p.cone_axis is not None or p.feed_frame]
    R = np.broadcast_to(np.eye(3), (n_pts, 3, 3)).copy()
    if special:
        from solver.relevance import feature_frames

        T = k.nominal_pose(q0)
        for i in special:
            sel = np.flatnonzero(index == i)
            R[sel] = feature_frames(processes[i], T[sel, :3, :3], T[sel, :3, 3])

    def equations() -> tuple[Any, Any]:
        twist, _ = k.error_twist(q0)
        A = to_feature_frame(R, k.jacobian(q0)) * relevant[:, :, None]
        b = -to_feature_frame(R, twist) * relevant
        return A, b

    scale, _tol = _row_weights(settings)
    w = settings.weights

    def min_norm(A: Any, b: Any) -> Any:
        # minimum weighted 2-norm: d = W^-1 As^T (As As^T + eps I)^-1 bs, batched
        As = A * scale[None, :, None] / w[None, None, :]
        bs = b * scale
        G = np.einsum("nij,nkj->nik", As, As)
        # unit diagonal on the rows F removes, a tiny one against rank loss at the poles
        G[:, np.arange(6), np.arange(6)] += np.where(relevant, 1e-12, 1.0)
        y = np.linalg.solve(G, bs[..., None])[..., 0]
        return np.einsum("nji,nj->ni", As, y) / w

    t_eq, (A, b) = best(equations, repeats)
    t_floor, d_floor = best(lambda: min_norm(A, b), repeats)

    # naive: one cvxpy problem per point on an evenly spaced sample
    import cvxpy as cp

    lower, upper, _, _ = _bounds(machine, q0, settings)
    pick = np.unique(np.linspace(0, n_pts - 1, min(sample, n_pts)).astype(int))

    def naive() -> dict[str, int]:
        naive_status: dict[str, int] = {}
        for i in pick:
            rows = np.flatnonzero(relevant[i])
            d = cp.Variable(A.shape[2])
            bounds = [d >= lower[i], d <= upper[i]]
            Ai, bi = A[i, rows] * scale[rows, None], b[i, rows] * scale[rows]
            prob = cp.Problem(cp.Minimize(w @ cp.abs(d)), [Ai @ d == bi, *bounds])
            prob.solve(solver=cp.CLARABEL)
            status = str(prob.status)
            if status not in ("optimal", "optimal_inaccurate"):
                # naive relaxation: the smallest residual, then nothing more
                prob = cp.Problem(cp.Minimize(cp.sum_squares(Ai @ d - bi)), bounds)
                prob.solve(solver=cp.CLARABEL)
                status = "relaxed-" + str(prob.status)
            naive_status[status] = naive_status.get(status, 0) + 1
        return naive_status

    # Interleaved repeats, medians of each: the ratio of two timings taken minutes apart
    # moved by 2x with the load of a shared machine.
    t_opts, t_naives = [], []
    for _ in range(repeats):
        t_opt_one, outcome = best(optimized, 1)
        t_naive_one, naive_status = best(naive, 1)
        t_opts.append(t_opt_one)
        t_naives.append(t_naive_one)
    t_opt = statistics.median(t_opts)
    t_naive_sample = statistics.median(t_naives)
    per_point_naive = t_naive_sample / len(pick)
    agree = float(np.max(np.abs(d_floor - (outcome.correction * machine.to_internal()))))
    return {
        "points": n_pts,
        "optimized_seconds": t_opt,
        "optimized_iterations": outcome.iterations,
        "equations_seconds": t_eq,
        "floor_seconds": t_floor,
        "floor_vs_optimized_max_abs": agree,
        "naive_sample": len(pick),
        "naive_sample_seconds": t_naive_sample,
        "naive_seconds_extrapolated": per_point_naive * n_pts,
        "naive_status": naive_status,
        "peak_rss": _peak_rss_self(),
    }


# ------------------------------------------------------------------------- driver
@dataclass
class Run:
    """One measured run (or a failure)."""

    seconds: float | None
    peak_rss: int | None
    info: dict[str, Any] = field(default_factory=dict)
    error: str | None = None


def _python() -> list[str]:
    return [sys.executable, "-m", "bench.run"]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    old = env.get("PYTHONPATH")
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + old if old else "")
    env.setdefault("VECOMP_COMPUTE_TIME_LIMIT", "100000")
    env.setdefault("VECOMP_MAX_BODY_BYTES", str(1 << 30))
    return env


def _wait4(proc: subprocess.Popen[bytes], timeout: float) -> tuple[int, int, bool, float]:
    """Wait for proc (killing it after timeout); returns (status, peak RSS bytes, timed out,
    CPU seconds of the child). The peak adds those of its children (the core's workers),
    sampled while it runs; their CPU is in wait4's (they are waited for before it exits)."""
    deadline = time.monotonic() + timeout
    kids = _Children(proc.pid)
    while True:
        pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
        if pid:
            proc.returncode = os.waitstatus_to_exitcode(status)
            cpu = usage.ru_utime + usage.ru_stime
            return proc.returncode, int(usage.ru_maxrss) * 1024 + kids.peak_bytes(), False, cpu
        kids.sample()
        if time.monotonic() > deadline:
            os.killpg(proc.pid, signal.SIGKILL)
            _, status, usage = os.wait4(proc.pid, 0)
            proc.returncode = -9
            return -9, int(usage.ru_maxrss) * 1024, True, usage.ru_utime + usage.ru_stime
        time.sleep(0.02)


def _run_json(cmd: Sequence[str], timeout: float) -> Run:
    """Run a worker subprocess that prints one JSON object as its last stdout line."""
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(
            list(cmd), stdout=out, stderr=err, env=_env(), cwd=ROOT, start_new_session=True
        )
        code, peak, timed_out, _cpu = _wait4(proc, timeout)
        out.seek(0)
        err.seek(0)
        stdout, stderr = out.read().decode(), err.read().decode()
    if timed_out:
        return Run(None, peak, error=f"timeout > {timeout:.0f} s")
    if code != 0:
        tail = stderr.strip().splitlines()[-1:] or [f"exit status {code}"]
        return Run(None, peak, error=tail[0][:200])
    info = json.loads(stdout.strip().splitlines()[-1])
    return Run(info.get("seconds"), info.get("peak_rss", peak), info)


def _run_cli(program: Path, output: Path, timeout: float) -> Run:
    exe = shutil.which("vecomp", path=str(Path(sys.executable).parent)) or "vecomp"
    cmd = [exe, "compensate", str(program), "--machine", MACHINE, "-o", str(output),
           "--progress", "off"]  # fmt: skip
    with tempfile.TemporaryFile() as err:
        t = time.perf_counter()
        proc = subprocess.Popen(
            cmd, stdout=subprocess.DEVNULL, stderr=err, env=_env(), cwd=ROOT,
            start_new_session=True,
        )  # fmt: skip
        code, peak, timed_out, cpu = _wait4(proc, timeout)
        seconds = time.perf_counter() - t
        err.seek(0)
        stderr = err.read().decode()
    if timed_out:
        return Run(None, peak, error=f"timeout > {timeout:.0f} s")
    if code != 0:
        tail = stderr.strip().splitlines()[-1:] or [f"exit status {code}"]
        return Run(None, peak, error=tail[0][:200])
    return Run(seconds, peak, {"cpu_seconds": cpu})


class Server:
    """A uvicorn server of service.main:app on 127.0.0.1 (a free port), stopped by stop()."""

    def __init__(self) -> None:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            self.port = int(s.getsockname()[1])
        self.log = tempfile.TemporaryFile()  # noqa: SIM115 (closed by stop())
        cmd = [sys.executable, "-m", "uvicorn", "service.main:app", "--host", "127.0.0.1",
               "--port", str(self.port), "--log-level", "warning"]  # fmt: skip
        self.proc = subprocess.Popen(
            cmd, stdout=self.log, stderr=self.log, env=_env(), cwd=ROOT, start_new_session=True
        )
        self.url = f"http://127.0.0.1:{self.port}"
        deadline = time.monotonic() + 60
        while True:
            if self.proc.poll() is not None:
                self.log.seek(0)
                raise RuntimeError(f"uvicorn exited: {self.log.read().decode()[-500:]}")
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.2):
                    break
            except OSError:
                if time.monotonic() > deadline:
                    self.stop()
                    raise RuntimeError("uvicorn did not start within 60 s") from None
                time.sleep(0.1)

    def cpu_seconds(self) -> float:
        """CPU time (user + system) the server process and its children (the core's workers)
        have used so far."""
        return _cpu_of(self.proc.pid) + sum(_cpu_of(c) for c in _children(self.proc.pid))

    def peak_rss(self) -> int | None:
        """The server's peak resident memory plus its children's (the core's workers)."""
        own = _vm_hwm(self.proc.pid)
        if not own:
            return None
        return own + sum(_vm_hwm(c) for c in _children(self.proc.pid))

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.log.close()


def _run_http(server: Server, program: Path, output: Path, machine: dict[str, Any],
              timeout: float, include_points: bool = False) -> Run:  # fmt: skip
    """One request; CPU time = the server's + this client's (encoding, decoding, file I/O).
    include_points: the API's default, a record per point in the response."""
    t = time.perf_counter()
    c_client, c_server = time.process_time(), server.cpu_seconds()
    body = json.dumps(
        {"program": program.read_text(), "machine": machine, "strategy": "optimized",
         "options": {"include_points": include_points}}
    ).encode()
    req = urllib.request.Request(
        server.url + "/v1/compensate", data=body, method="POST",
        headers={"Content-Type": "application/json", "Accept": "application/json"},
    )  # fmt: skip
    try:
        with urllib.request.urlopen(req, timeout=timeout) as resp:
            data = json.loads(resp.read())
    except urllib.error.HTTPError as exc:
        return Run(None, server.peak_rss(), error=f"HTTP {exc.code}: {exc.read()[:200]!r}")
    except (TimeoutError, urllib.error.URLError) as exc:
        return Run(None, server.peak_rss(), error=f"timeout or connection error: {exc}")
    output.write_text(data["program"])
    cpu = time.process_time() - c_client + server.cpu_seconds() - c_server
    return Run(time.perf_counter() - t, server.peak_rss(), {"cpu_seconds": cpu})


# ------------------------------------------------------------------------- report
def _fmt_s(v: float | None) -> str:
    return "-" if v is None else f"{v:.2f}"


def _fmt_mb(v: int | None) -> str:
    return "-" if v is None else f"{v / 1e6:.0f}"


def _median(runs: list[Run]) -> float | None:
    ok = [r.seconds for r in runs if r.seconds is not None]
    return statistics.median(ok) if ok and len(ok) == len(runs) else None


def _median_cpu(runs: list[Run]) -> float | None:
    ok = [r.info["cpu_seconds"] for r in runs if r.seconds is not None and "cpu_seconds" in r.info]
    return statistics.median(ok) if ok and len(ok) == len(runs) else None


def _peak(runs: list[Run]) -> int | None:
    peaks = [r.peak_rss for r in runs if r.peak_rss is not None]
    return max(peaks) if peaks else None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m bench.run", description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )  # fmt: skip
    parser.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    parser.add_argument("--paths", nargs="+", choices=PATHS, default=list(PATHS),
                        help="inprocess (include_points=false), points (include_points=true), "
                        "cli, http (include_points=false), http-points (include_points=true, "
                        "the API's default)")  # fmt: skip
    parser.add_argument("--repeats", type=int, default=3, help="runs per size and path")
    parser.add_argument("--max-repeat-seconds", type=float, default=60.0,
                        help="no further repeats once a run took longer than this")
    parser.add_argument("--timeout", type=float, default=600.0, help="seconds per run")
    parser.add_argument("--naive-sample", type=int, default=200,
                        help="points of the cvxpy-per-point sample")
    parser.add_argument("--no-ratios", action="store_true")
    parser.add_argument("--drilling", choices=("auto", *DRILLING_STYLES), default="auto",
                        help="auto: G81 cycles if the pipeline writes them, else unrolled G1")
    parser.add_argument("--workdir", type=Path, default=None,
                        help="where programs and outputs go (default: a temporary folder)")
    parser.add_argument("--json", type=Path, default=None, help="also write the results here")
    parser.add_argument("--quick", action="store_true",
                        help="smoke run: 2000 lines, one repeat, 20-point naive sample")
    # internal: worker modes, run in fresh subprocesses
    parser.add_argument("--worker", choices=("inprocess", "ratios", "feasibility"),
                        help=argparse.SUPPRESS)
    parser.add_argument("--program", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--output", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--include-points", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)

    if args.worker:
        if args.worker == "inprocess":
            res = _worker_inprocess(args.program, args.output, args.include_points)
        elif args.worker == "ratios":
            res = _worker_ratios(args.program, args.naive_sample, args.repeats)
        else:
            res = _feasibility(args.program)
        print(json.dumps(res))
        return 0

    if args.quick:
        args.sizes, args.repeats, args.naive_sample = [2000], 1, 20
    sizes = sorted(set(args.sizes))
    own_dir = args.workdir is None
    work = Path(tempfile.mkdtemp(prefix="vecomp-bench-")) if own_dir else args.workdir
    work.mkdir(parents=True, exist_ok=True)
    try:
        return _bench(args, sizes, work)
    finally:
        if own_dir:
            shutil.rmtree(work, ignore_errors=True)


def _say(msg: str) -> None:
    print(msg, flush=True)


def _bench(args: argparse.Namespace, sizes: list[int], work: Path) -> int:
    import platform

    import numpy as np

    from solver import __version__
    from solver.api import bundled_machines

    _say(f"vecomp {__version__} benchmark: Python {platform.python_version()}, numpy "
         f"{np.__version__}, {os.cpu_count()} CPUs, machine {MACHINE}, strategy optimized, "
         f"all constraints on (defaults)")  # fmt: skip
    drilling = args.drilling
    if drilling == "auto":
        probe = work / "probe-g81.nc"
        probe.write_text(probe_text("g81"))
        r = _run_json([*_python(), "--worker", "feasibility", "--program", str(probe)],
                      args.timeout)  # fmt: skip
        ok = r.error is None and r.info.get("ok")
        drilling = "g81" if ok else "g1"
        if not ok:
            _say(f"NOTE: the program with G81 drilling cycles is refused: "
                 f"{r.error or r.info.get('error')}")  # fmt: skip
            _say("      timing the same program with the holes unrolled into G0/G1 moves")
    _say(f"drilling: {drilling}; sizes {sizes}; paths {args.paths}; repeats <= {args.repeats}\n")
    machine = bundled_machines()[MACHINE]
    results: dict[str, dict[int, list[Run]]] = {p: {} for p in args.paths}
    programs = {n: write_program(n, work / f"bench-{n}-{drilling}.nc", drilling) for n in sizes}

    too_slow: list[int] = []  # sizes at which a run timed out or failed: larger ones are skipped

    def one_run(path: str, n: int, rep: int, server: Server | None) -> Run:
        out = work / f"out-{path}-{n}.nc"
        if path in ("inprocess", "points"):
            cmd = [*_python(), "--worker", "inprocess", "--program", str(programs[n]),
                   "--output", str(out)]  # fmt: skip
            if path == "points":
                cmd.append("--include-points")
            run = _run_json(cmd, args.timeout)
        elif path == "cli":
            run = _run_cli(programs[n], out, args.timeout)
        else:
            assert server is not None
            run = _run_http(server, programs[n], out, machine, args.timeout,
                            include_points=path == "http-points")  # fmt: skip
        label = f"{run.seconds:.2f} s" if run.seconds is not None else run.error
        _say(f"  {path:9s} {n:>9,d} lines  run {rep + 1}: {label}")
        return run

    for path in args.paths:
        runs_of: dict[int, list[Run]] = {n: [] for n in sizes}
        if path.startswith("http"):
            # one fresh server per size (its peak memory is that size's), repeats in a row
            for n in sizes:
                if too_slow and n >= min(too_slow):
                    _say(f"  {path:9s} {n:>9,d} lines  skipped (a smaller or equal size timed "
                         f"out or failed)")  # fmt: skip
                    break
                server = Server()
                try:
                    for rep in range(args.repeats):
                        run = one_run(path, n, rep, server)
                        runs_of[n].append(run)
                        if run.seconds is None:
                            too_slow.append(n)
                            break
                        if run.seconds > args.max_repeat_seconds:
                            break
                finally:
                    server.stop()
        else:
            # Repeats interleaved over the sizes (10^4, 10^5, 10^6, 10^4, ...): the machine's
            # own speed drifts by up to 1.7x over the minutes a size's runs take, and the
            # scaling ratio compares sizes; interleaved, the drift falls on every size alike.
            done: set[int] = set()  # sizes with no further repeat
            for rep in range(args.repeats):
                for n in sizes:
                    if n in done:
                        continue
                    if too_slow and n >= min(too_slow):
                        _say(f"  {path:9s} {n:>9,d} lines  no further runs (a smaller or equal "
                             f"size timed out or failed)")  # fmt: skip
                        done.add(n)
                        continue
                    run = one_run(path, n, rep, None)
                    runs_of[n].append(run)
                    if run.seconds is None:
                        too_slow.append(n)
                        done.add(n)
                    elif run.seconds > args.max_repeat_seconds:
                        done.add(n)
        for n in sizes:
            if runs_of[n]:
                results[path][n] = runs_of[n]

    ratios: Run | None = None
    if not args.no_ratios:
        n0 = sizes[0]
        _say(f"\n  ratios on the points of the {n0:,d}-line program ...")
        ratios = _run_json(
            [*_python(), "--worker", "ratios", "--program", str(programs[n0]),
             "--naive-sample", str(args.naive_sample), "--repeats", str(args.repeats)],
            args.timeout * 3,
        )

    _report(args, sizes, results, ratios, drilling)
    return 0


def _report(args: argparse.Namespace, sizes: list[int], results: dict[str, dict[int, list[Run]]],
            ratios: Run | None, drilling: str) -> None:  # fmt: skip
    _say("\n| path | lines | runs | median s | CPU s | lines/s | peak RSS MB | parse | "
         "compensate | points | write | other |")  # fmt: skip
    _say("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for path, by_size in results.items():
        for n in sizes:
            runs = by_size.get(n)
            if not runs:
                continue
            med = _median(runs)
            rate = f"{n / med:,.0f}" if med else "-"
            ph: dict[str, float] = {}
            good = [r for r in runs if r.seconds is not None and "phases" in r.info]
            if good:
                keys = good[0].info["phases"].keys()
                ph = {k: statistics.median(r.info["phases"][k] for r in good) for k in keys}
            ph_other = ph.get("other", 0.0) + ph.get("read_file", 0.0) + ph.get("write_file", 0.0)
            cells = [ph.get("parse"), ph.get("compensate"), ph.get("points"), ph.get("write"),
                     ph_other if ph else None]  # fmt: skip
            status = _fmt_s(med) if med is not None else next(
                (r.error or "?" for r in runs if r.seconds is None), "-")
            cpus = [r.info["cpu_seconds"] for r in runs if "cpu_seconds" in r.info]
            cpu = _fmt_s(statistics.median(cpus)) if cpus else "-"
            _say(f"| {path} | {n:,d} | {len(runs)} | {status} | {cpu} | {rate} | "
                 f"{_fmt_mb(_peak(runs))} | " + " | ".join(_fmt_s(c) for c in cells) + " |")
    extra = [(p, n, r.info) for p, bs in results.items() for n, rs in bs.items() for r in rs[:1]
             if r.info.get("points")]  # fmt: skip
    if extra:
        _say("\npoints / LP iterations / flags (first run of each size):")
        for p, n, info in extra:
            if p == "inprocess":
                _say(f"  {n:>9,d} lines: {info['points']:,d} points, {info['iterations']} "
                     f"iterations, flags {info['flags']}")  # fmt: skip

    ratio_floor = ratio_naive = None
    if ratios is not None:
        if ratios.error:
            _say(f"\nratios: failed: {ratios.error}")
        else:
            r = ratios.info
            ratio_floor = r["optimized_seconds"] / r["floor_seconds"]
            ratio_naive = r["naive_seconds_extrapolated"] / r["optimized_seconds"]
            pts = r["points"]
            _say(f"\nratios on the same {pts:,d} points (one process):")
            _say(f"  optimized compensate_points     {r['optimized_seconds']:9.3f} s  "
                 f"({pts / r['optimized_seconds']:,.0f} points/s, "
                 f"{r['optimized_iterations']} iterations)")  # fmt: skip
            _say(f"  numpy min-2-norm solve (floor)  {r['floor_seconds']:9.4f} s  "
                 f"({pts / r['floor_seconds']:,.0f} points/s); equations (twist + Jacobian + "
                 f"frames) {r['equations_seconds']:.3f} s")  # fmt: skip
            _say(f"  cvxpy per point (naive)         {r['naive_seconds_extrapolated']:9.1f} s  "
                 f"(extrapolated from {r['naive_sample']} points in "
                 f"{r['naive_sample_seconds']:.2f} s; {r['naive_status']})")  # fmt: skip
            _say(f"  optimized / floor = {ratio_floor:,.0f}x slower; cvxpy / optimized = "
                 f"{ratio_naive:,.1f}x faster")  # fmt: skip
    _targets(sizes, results, ratio_naive, drilling)
    if args.json:
        payload = {
            "drilling": drilling,
            "results": {p: {str(n): [r.__dict__ for r in rs] for n, rs in bs.items()}
                        for p, bs in results.items()},
            "ratios": None if ratios is None else ratios.__dict__,
        }
        args.json.write_text(json.dumps(payload, indent=1, default=str))


def _targets(sizes: list[int], results: dict[str, dict[int, list[Run]]],
             ratio_naive: float | None, drilling: str) -> None:  # fmt: skip
    def verdict(ok: bool | None) -> str:
        return "n/a " if ok is None else ("PASS" if ok else "MISS")

    rows: list[tuple[str, str, bool | None]] = []
    inproc = results.get("inprocess", {})
    big = max(sizes)
    med_big = _median(inproc.get(big, [])) if inproc.get(big) else None
    if big == 1_000_000 and inproc.get(big):
        shown = f"{med_big:.2f} s" if med_big is not None else str(inproc[big][-1].error)
        rows.append(("1e6 lines in process <= 10 s", shown,
                     med_big is not None and med_big <= TARGET_1M_SECONDS))  # fmt: skip
    elif big >= 1_000_000 or not inproc:
        rows.append(("1e6 lines in process <= 10 s", "not measured", None))
    else:
        # a smaller size that already took more than 10 s cannot meet the target at 1e6
        last = inproc.get(big, [])
        failed = med_big is None and bool(last)
        slow = failed or (med_big is not None and med_big > TARGET_1M_SECONDS)
        shown = (f"{big:,d} lines took {_fmt_s(med_big)} s" if med_big is not None
                 else f"{big:,d} lines: {last[-1].error if last else '-'}")  # fmt: skip
        rows.append(("1e6 lines in process <= 10 s", shown, False if slow else None))
    http = results.get("http", {})
    for label, med in (("wall", _median), ("CPU", _median_cpu)):
        overheads = []
        for n in sizes:
            a, h = med(inproc.get(n, [])), med(http.get(n, []))
            if a and h:
                overheads.append((n, h / a - 1.0))
        if overheads:
            n, ov = overheads[-1]
            rows.append((f"HTTP overhead <= 25 % ({label}, {n:,d} lines)", f"{100 * ov:+.0f} %",
                         ov <= TARGET_HTTP_OVERHEAD))  # fmt: skip
        else:
            rows.append((f"HTTP overhead <= 25 % ({label})", "not measured", None))
    a, h = _median(results.get("points", {}).get(big, [])), _median(
        results.get("http-points", {}).get(big, []))
    if a and h:  # the API's default request against the same records in process: shown only
        rows.append((f"HTTP overhead, points paths (wall, {big:,d} lines)",
                     f"{100 * (h / a - 1):+.0f} %", None))  # fmt: skip
    # the target is for the end-to-end paths (in process, CLI, HTTP); the points path
    # adds the per-point records the issue does not ask for, shown beside it
    for label, names in (("", ("inprocess", "cli", "http")),
                         (", points paths", ("points", "http-points"))):
        peaks = [(n, _peak(rs)) for path, bs in results.items() if path in names
                 for n, rs in bs.items()]  # fmt: skip
        peaks_ok = [(n, p) for n, p in peaks if p is not None]
        if peaks_ok:
            n, p = max(peaks_ok, key=lambda x: x[1])
            within = p <= TARGET_PEAK_BYTES if not label else None
            rows.append((f"peak RSS <= 1.5 GB{label} (largest: {n:,d} lines)",
                         f"{p / 1e9:.2f} GB", within))  # fmt: skip
    for label, med in (("wall", _median), ("CPU", _median_cpu)):
        scal = []
        for a, b in itertools.pairwise(sizes):
            ta, tb = med(inproc.get(a, [])), med(inproc.get(b, []))
            if ta and tb:
                scal.append((a, b, (tb / ta) / (b / a)))
        if scal:
            worst = max(scal, key=lambda x: x[2])
            rows.append((f"10x lines <= 11x time ({label}, {worst[0]:,d} -> {worst[1]:,d})",
                         f"{10 * worst[2]:.1f}x per 10x", 10 * worst[2] <= TARGET_SCALING))
        else:
            rows.append((f"10x lines <= 11x time ({label})", "not measured", None))
    rows.append(("cvxpy per point / optimized >= 100x",
                 "not measured" if ratio_naive is None else f"{ratio_naive:,.1f}x",
                 None if ratio_naive is None else ratio_naive >= TARGET_NAIVE_RATIO))
    _say(f"\ntargets of issue 5 (drilling: {drilling}):")
    for name, value, ok in rows:
        _say(f"  {verdict(ok)}  {name:56s} {value}")
    _say("  (wall-time verdicts hold on an idle machine; the CPU ones also under load)")


if __name__ == "__main__":
    raise SystemExit(main())
