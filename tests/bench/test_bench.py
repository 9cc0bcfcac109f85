"""The benchmark programs are what they claim, and the benchmark runs at its smallest size."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from bench.generate import probe_text, program_lines, program_text
from solver import api
from solver.gcode import ReadOptions, read_program

ROOT = Path(__file__).resolve().parents[2]
DEMO = "demo-wCBXbZYt"


def test_programs_are_deterministic_and_exact_in_length() -> None:
    for n in (20, 2000, 7001):
        assert len(program_lines(n)) == n
        text = program_text(n)
        assert text.count("\n") == n
        assert text == program_text(n)
    assert program_text(5000, "g1") != program_text(5000, "g81")


def test_program_content_within_travel() -> None:
    machine = api.load_machine(api.bundled_machines()[DEMO])
    text = program_text(7000)
    assert "G81" in text and "PROCESS=face_milling" in text and "PROCESS=flank_milling" in text
    prog = read_program(text, machine.axis_names, ReadOptions())
    lo, hi = machine.limits()
    assert np.all(prog.positions >= lo) and np.all(prog.positions <= hi)
    b = prog.positions[:, machine.axis_names.index("B")]
    assert np.any(b < -1.0) and np.any(b > 1.0)  # B passes through 0 in five-axis moves
    assert np.count_nonzero(np.diff(np.sign(b[b != 0]))) > 10
    for style in ("g81", "g1"):
        read_program(probe_text(style), machine.axis_names, ReadOptions())


def test_bench_quick_runs_and_prints_figures() -> None:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if "PYTHONPATH" in env else "")
    proc = subprocess.run(
        [sys.executable, "-m", "bench.run", "--quick"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = proc.stdout
    assert "| path | lines |" in out
    for path in ("inprocess", "points", "cli", "http"):
        assert f"| {path} | 2,000 |" in out
    assert "cvxpy per point (naive)" in out
    assert "targets of issue 5" in out


def test_drilling_program_is_one_cycle_of_the_holes_asked_for() -> None:
    from bench.drilling import drilling_text
    from solver.gcode.program import KIND_HOLE

    machine = api.load_machine(api.bundled_machines()[DEMO])
    prog = read_program(drilling_text(450), machine.axis_names, ReadOptions())
    holes = prog.kind == KIND_HOLE
    assert np.count_nonzero(holes) == 450 and drilling_text(450).count("G98 G81") == 1
    z = prog.positions[holes, machine.axis_names.index("Z")]
    assert np.all(z == z[0])  # one depth
    lo, hi = machine.limits()
    assert np.all(prog.positions >= lo) and np.all(prog.positions <= hi)


def test_bench_drilling_runs_and_prints_figures() -> None:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if "PYTHONPATH" in env else "")
    proc = subprocess.run(
        [sys.executable, "-m", "bench.drilling", "--sizes", "300", "3000"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "10x the holes (300 -> 3000)" in proc.stdout
    rows = [line.split() for line in proc.stdout.splitlines()[1:3]]
    assert [r[0] for r in rows] == ["300", "3000"] and all(float(r[1]) > 0 for r in rows)
