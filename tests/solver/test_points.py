"""The per-point records as columns: each record and the JSON of all of them are what one
record object per point gives (the definition of api.md `points`), chunked or not, compiled or
not."""

from __future__ import annotations

import json

import numpy as np
import pytest

import solver.points as points_mod
from service import schemas
from solver import api
from solver.compensation import CAUSE_NAMES
from solver.gcode import _text
from solver.points import PointTable, _records_py
from solver.result import FLAG_NAMES, PointResult

PROGRAM = """G21 G90
G0 Z50
G0 X100 Y200 B20 C30
(VECOMP PROCESS=face_milling)
G1 Z-5 F500
G1 X110 Y195 B0 C31
G1 X120 Y190 B0 C32
(VECOMP PROCESS=drilling)
G1 X130 Y185 B0.0001 C33
G1 X140 Y180 B22 C34
M30
"""


@pytest.fixture(scope="module")
def run() -> tuple[api.ProgramCompensation, list[str], list[int]]:
    machine = api.load_machine(api.bundled_machines()["demo-wCBXbZYt"])
    out = api.compensate_program(PROGRAM, machine, options=api.CompensateOptions(idle_axes="free"))
    prog = api.read_program(PROGRAM, machine.axis_names)
    processes, index = api.assign_processes(prog.line, PROGRAM.count("\n"), (), [
        (d.line, d.params) for d in prog.directives])  # fmt: skip
    return out, [processes[i].name for i in index], prog.line.tolist()


def _records(out: api.ProgramCompensation, names: list[str], lines: list[int]
             ) -> list[PointResult]:  # fmt: skip
    """One record per point from the outcome, as the API defines them (the former per-point
    construction)."""
    o = out.outcome
    assert o is not None
    axes = ("X", "Y", "Z", "B", "C")
    recs = []
    for i in range(len(o.cause)):
        def num(v: float) -> float | None:
            return float(v) if np.isfinite(v) else None

        recs.append(PointResult(
            line=lines[i],
            axes=dict(zip(axes, o.commands[i].tolist(), strict=True)),
            correction=dict(zip(axes, o.correction[i].tolist(), strict=True)),
            error=o.error[i].tolist(), residual=o.residual[i].tolist(),
            ratio_linear=num(o.ratio_linear[i]), ratio_angular=num(o.ratio_angular[i]),
            flags=[f for f in FLAG_NAMES if o.flags[f][i]],
            process=names[i], cause=CAUSE_NAMES.get(int(o.cause[i])),
        ))  # fmt: skip
    return recs


def _model_json(recs: list[PointResult]) -> object:
    """The JSON pydantic writes for these records in a response (non-finite numbers: null)."""
    resp = schemas.CompensateResponse.model_construct(
        program="", summary=None, points=[schemas.Point(**vars(r)) for r in recs],
        inserted_words=0, warnings=[], passthrough=[],
    )  # fmt: skip
    return json.loads(resp.model_dump_json(include={"points"}))["points"]


def test_records_are_the_outcome_point_by_point(
    run: tuple[api.ProgramCompensation, list[str], list[int]],
) -> None:
    out, names, lines = run
    assert isinstance(out.points, PointTable)
    want = _records(out, names, lines)
    assert list(out.points) == want
    assert out.points[-1] == want[-1] and out.points[1:3] == want[1:3]
    assert [p.line for p in out.points] == [2, 3, 5, 6, 7, 9, 10]  # the program's move lines
    assert {p.process for p in out.points} == {"all", "face_milling", "drilling"}
    assert any(p.cause == "unknown_position" for p in out.points)
    with pytest.raises(IndexError):
        out.points[len(want)]


@pytest.mark.parametrize("compiled", [True, False])
@pytest.mark.parametrize("size", [1, 3, 16384])
def test_json_is_what_the_models_give(
    run: tuple[api.ProgramCompensation, list[str], list[int]], size: int, compiled: bool,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    out, names, lines = run
    if not compiled:
        monkeypatch.setattr(points_mod, "_text", None)
    table = out.points
    assert isinstance(table, PointTable)
    got = json.loads(b"".join(table.json_chunks(size)))
    assert got == _model_json(_records(out, names, lines))
    text = b"".join(table.json_chunks(size, one_per_line=True))
    assert json.loads(text) == got
    rows = text.split(b"\n")  # "[", a record per line (with its comma), "]"
    assert rows[0] == b"[" and rows[-1] == b"]" and len(rows) == len(table) + 2
    assert [json.loads(r.rstrip(b",")) for r in rows[1:-1]] == got


def test_json_of_odd_values_and_no_points(monkeypatch: pytest.MonkeyPatch) -> None:
    """NaN and infinities (null), a NaN ratio, every flag, a process name that JSON escapes,
    large and tiny numbers; zero points."""
    rng = np.random.default_rng(4)
    n = 9
    err = rng.normal(0, 1e-5, (n, 6))
    err[0, 2], err[1, 3], err[2, 4] = np.nan, np.inf, -np.inf
    ratio = rng.uniform(0, 3, n)
    ratio[3] = np.nan
    flags = rng.random((n, len(FLAG_NAMES))) < 0.5
    flags[4] = True
    table = PointTable(
        axis_names=("X", "Y", "Z", "A", "C"), line=np.arange(1, n + 1) * 7,
        axes=rng.uniform(-1e6, 1e6, (n, 5)).round(4), correction=rng.normal(0, 1e-3, (n, 5)),
        error=err, residual=err * 1e-3, ratio_linear=ratio, ratio_angular=ratio[::-1].copy(),
        flags=flags, process=rng.integers(0, 2, n), process_names=('a "quoted", name', "b\\c"),
        cause=rng.integers(0, 4, n),
        cause_names=tuple(CAUSE_NAMES.get(c) for c in range(4)),
    )  # fmt: skip
    recs = list(table)
    assert recs[0].error[2] is not None and np.isnan(recs[0].error[2])  # as the outcome holds
    want = _model_json(recs)
    for compiled in (True, False):
        monkeypatch.setattr(points_mod, "_text", _text if compiled else None)
        for size in (1, 4, 100):
            assert json.loads(b"".join(table.json_chunks(size))) == want
    empty = PointTable(
        axis_names=("X",), line=np.zeros(0, np.int64), axes=np.zeros((0, 1)),
        correction=np.zeros((0, 1)), error=np.zeros((0, 6)), residual=np.zeros((0, 6)),
        ratio_linear=np.zeros(0), ratio_angular=np.zeros(0),
        flags=np.zeros((0, len(FLAG_NAMES)), bool), process=np.zeros(0, np.int64),
        process_names=("all",), cause=np.zeros(0, np.int64), cause_names=(None,),
    )  # fmt: skip
    assert b"".join(empty.json_chunks()) == b"[]" and list(empty) == []


@pytest.mark.parametrize("write", [_text.records, _records_py])
def test_records_writer_checks_its_counts(write: object) -> None:
    assert callable(write)
    frags, tails = (b"<a>", b"<b>"), (b"}", b"!}")
    ok = write(b"1.5,2,3,-4e-05", b"10,11", frags, tails, np.array([0, 1]), b"{", b",{")
    assert ok == b"{10<a>1.5<b>2},{11<a>3<b>-4e-05!}"
    with pytest.raises(ValueError):
        write(b"1,2,3", b"10,11", frags, tails, np.array([0, 1]), b"{", b",{")
    with pytest.raises(ValueError):
        write(b"1,2,3,4", b"10", frags, tails, np.array([0, 1]), b"{", b",{")
    with pytest.raises((ValueError, IndexError)):
        write(b"1,2,3,4", b"10,11", frags, tails, np.array([0, 2]), b"{", b",{")
