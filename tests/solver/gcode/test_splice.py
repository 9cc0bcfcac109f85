"""The compiled formatter of the writer (solver/gcode/_splice.c) against format_number and the
numpy formatter it replaces."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from solver.gcode import runs
from solver.gcode.numbers import format_number

_splice = runs._splice


def test_compiled_formatter_is_built() -> None:
    assert _splice is not None


entries = st.lists(
    st.tuples(
        st.integers(-(10**15) + 1, 10**15 - 1) | st.integers(-30000, 30000),
        st.sampled_from([4, 5]),
        st.booleans(),  # plus
        st.booleans(),  # lead
        st.sampled_from([0, ord("X"), ord("b")]),  # inserted word letter
        st.booleans(),  # blank before it
        st.integers(0, 6),  # replaced length
    ),
    max_size=12,
)


@settings(max_examples=300, deadline=None)
@given(entries, st.binary(min_size=0, max_size=80))
def test_splice_matches_format_number_and_numpy(items: list, filler: bytes) -> None:
    assert _splice is not None
    region = bytearray()
    p, q, units, res, plus, lead, letter, blank = [], [], [], [], [], [], [], []
    want = bytearray()
    for u, rv, pl, ld, let, bl, length in items:
        region += filler[:7]
        want += filler[:7]
        p.append(len(region))
        region += b"#" * length
        q.append(len(region))
        like = ("+" if pl else "") + (".5" if ld else "0.5")
        text = format_number(u / 10**rv if abs(u) < 10**14 else 0.0, rv, like)
        if abs(u) >= 10**14:  # 15+ digits do not round-trip a float: integers instead
            sign = "-" if u < 0 else ("+" if pl else "")
            ip, fp = divmod(abs(u), 10**rv)
            text = sign + str(ip) + "." + str(fp).zfill(rv)
        prefix = ((" " if bl else "") + chr(let)) if let else ""
        want += (prefix + text).encode()
        units.append(u)
        res.append(rv)
        plus.append(pl)
        lead.append(ld)
        letter.append(let)
        blank.append(bl and bool(let))
    region += filler
    want += filler
    P, Q = np.array(p, dtype=np.int64), np.array(q, dtype=np.int64)
    U, R = np.array(units, dtype=np.int64), np.array(res, dtype=np.int64)
    PL, LD, BL = (np.array(v, dtype=bool) for v in (plus, lead, blank))
    LT = np.array(letter, dtype=np.uint8)
    buf = np.frombuffer(bytes(region), dtype=np.uint8)
    flags = (PL | (LD << 1) | (BL << 2)).astype(np.uint8)
    got = _splice.splice(buf, P, Q, U, R, flags, LT)
    assert got == bytes(want)
    if len(units) and np.abs(U).max() < 10**12:  # numpy's formatter holds 12 integer digits
        mat, start = runs._format(U, R, np.unique(R).tolist(), PL, LD, LT, BL)
        assert runs._splice_numpy(buf, P, Q, mat, start) == got


def test_bad_splices_are_refused() -> None:
    assert _splice is not None
    buf = np.frombuffer(b"X1.0 Y2.0", dtype=np.uint8)
    one = np.ones(1, dtype=np.int64)
    z8 = np.zeros(1, dtype=np.uint8)
    with pytest.raises(ValueError, match="sorted"):
        _splice.splice(buf, np.array([5]), np.array([20]), one, 4 * one, z8, z8)
    with pytest.raises(ValueError, match="range"):
        _splice.splice(buf, one, one, one, 0 * one, z8, z8)
    with pytest.raises(TypeError, match="length of p"):
        _splice.splice(buf, one, np.ones(2, dtype=np.int64), one, 4 * one, z8, z8)
    with pytest.raises(TypeError, match="int64"):
        _splice.splice(buf, one.astype(np.int32), one, one, 4 * one, z8, z8)
