"""The per-point records of a compensated program (api.md `points`), kept as columns.

A million-line program has a million records: as Python objects (a `PointResult` with two
dicts, two lists and some thirty floats each) they took ~2.7 GB and ~10 s to build, and the
service's JSON response as many again. `PointTable` holds the same content in numpy arrays
(~200 bytes per point), gives a `PointResult` when one is asked for (`table[i]`, iteration),
and writes the JSON array of all records in chunks (`json_chunks`): the numbers by
pydantic-core's serializer (shortest round-trip text, non-finite as null), put together with
the keys by the compiled `records` of solver.gcode._text (the Python `_records_py` without it).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import overload

import numpy as np
import pydantic_core

from solver.result import FLAG_NAMES, PointResult
from solver.transforms import Array

try:  # the compiled record writer (solver/gcode/_text.c); Python's else
    from solver.gcode import _text  # type: ignore[attr-defined]
except ImportError:  # pragma: no cover - only in an unbuilt source tree
    _text = None

#: records per chunk of `json_chunks` (its text: ~650 bytes per record)
CHUNK = 16384


@dataclass
class PointTable(Sequence[PointResult]):
    """N records as columns: line (N,) 1-based; axes, correction (N, n) mm / deg (columns in
    `axis_names` order); error, residual (N, 6) mm / rad; ratio_linear, ratio_angular (N,)
    (NaN: undefined, None in a record); flags (N, len(FLAG_NAMES)) bool; process (N,) index
    into `process_names`; cause (N,) index into `cause_names` (None: no cause)."""

    axis_names: tuple[str, ...]
    line: Array
    axes: Array
    correction: Array
    error: Array
    residual: Array
    ratio_linear: Array
    ratio_angular: Array
    flags: Array
    process: Array
    process_names: tuple[str, ...]
    cause: Array
    cause_names: tuple[str | None, ...]

    def __len__(self) -> int:
        return int(self.line.shape[0])

    @overload
    def __getitem__(self, i: int) -> PointResult: ...

    @overload
    def __getitem__(self, i: slice) -> list[PointResult]: ...

    def __getitem__(self, i: int | slice) -> PointResult | list[PointResult]:
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(len(self)))]
        k = range(len(self))[i]  # negative indices, and IndexError beyond the end
        names = self.axis_names

        def num(v: float) -> float | None:
            return float(v) if np.isfinite(v) else None

        return PointResult(
            line=int(self.line[k]),
            axes=dict(zip(names, self.axes[k].tolist(), strict=True)),
            correction=dict(zip(names, self.correction[k].tolist(), strict=True)),
            error=self.error[k].tolist(),
            residual=self.residual[k].tolist(),
            ratio_linear=num(self.ratio_linear[k]),
            ratio_angular=num(self.ratio_angular[k]),
            flags=[f for f, on in zip(FLAG_NAMES, self.flags[k].tolist(), strict=True) if on],
            process=self.process_names[int(self.process[k])],
            cause=self.cause_names[int(self.cause[k])],
        )

    def __iter__(self) -> Iterator[PointResult]:
        return (self[k] for k in range(len(self)))

    def json_chunks(self, size: int = CHUNK, one_per_line: bool = False) -> Iterator[bytes]:
        """The JSON array of the records (what pydantic writes for a list of api.md points:
        keys in that order, non-finite numbers as null), in pieces of `size` records;
        one_per_line: a line feed before each record and before the closing bracket."""
        # the layout now, the text as it is read: what can fail does before the first piece
        return self._chunks(self._layout(), size, b"\n" if one_per_line else b"")

    def _chunks(self, layout: tuple[tuple[bytes, ...], tuple[bytes, ...], np.ndarray],
                size: int, nl: bytes) -> Iterator[bytes]:  # fmt: skip
        frags, tails, tail_id = layout
        first = True
        yield b"["
        for s in range(0, len(self), size):
            e = min(s + size, len(self))
            values = np.concatenate(
                [self.axes[s:e], self.correction[s:e], self.error[s:e], self.residual[s:e],
                 self.ratio_linear[s:e, None], self.ratio_angular[s:e, None]], axis=1,
            )  # fmt: skip
            nums = pydantic_core.to_json(values.ravel().tolist(), inf_nan_mode="null")[1:-1]
            lines = pydantic_core.to_json(self.line[s:e].tolist())[1:-1]
            head = nl + b'{"line":' if first else b"," + nl + b'{"line":'
            write = _records_py if _text is None else _text.records
            yield write(nums, lines, frags, tails, np.ascontiguousarray(tail_id[s:e]), head,
                        b"," + nl + b'{"line":')  # fmt: skip
            first = False
        yield (nl if len(self) else b"") + b"]"

    def _layout(self) -> tuple[tuple[bytes, ...], tuple[bytes, ...], np.ndarray]:
        """The key fragments before each number of a record, the distinct record tails
        (flags, process, cause) and each record's tail."""

        def js(v: object) -> bytes:
            return pydantic_core.to_json(v)

        keys = [js(a) for a in self.axis_names]
        frags = [b',"axes":{' + keys[0] + b":", *[b"," + k + b":" for k in keys[1:]]]
        frags += [b'},"correction":{' + keys[0] + b":", *[b"," + k + b":" for k in keys[1:]]]
        frags += [b'},"error":[', *[b","] * 5, b'],"residual":[', *[b","] * 5]
        frags += [b'],"ratio_linear":', b',"ratio_angular":']
        bits = self.flags.astype(np.int64) @ (1 << np.arange(len(FLAG_NAMES), dtype=np.int64))
        n_proc, n_cause = len(self.process_names), len(self.cause_names)
        code = (bits * n_proc + self.process.astype(np.int64)) * n_cause + self.cause
        uniq, tail_id = np.unique(code, return_inverse=True)
        tails = []
        for c in uniq.tolist():
            rest, cause = divmod(c, n_cause)
            flag_bits, proc = divmod(rest, n_proc)
            flags = [f for j, f in enumerate(FLAG_NAMES) if flag_bits >> j & 1]
            tails.append(b',"flags":' + js(flags) + b',"process":' + js(self.process_names[proc])
                         + b',"cause":' + js(self.cause_names[cause]) + b"}")  # fmt: skip
        return tuple(frags), tuple(tails), tail_id.astype(np.int64)


def _records_py(nums: bytes, lines: bytes, frags: tuple[bytes, ...], tails: tuple[bytes, ...],
                tail_id: np.ndarray, first: bytes, head: bytes) -> bytes:  # fmt: skip
    """solver.gcode._text.records in Python (see there): the same bytes."""
    m = len(frags)
    k = len(tail_id)
    if k == 0:
        if nums or lines:
            raise ValueError("nums / lines: not K * len(frags) / K items")
        return b""
    values = nums.split(b",")
    line_items = lines.split(b",")
    if len(values) != k * m or len(line_items) != k:
        raise ValueError("nums / lines: not K * len(frags) / K items")
    per = 2 * m + 3
    out: list[bytes] = [head] * (k * per)
    out[0] = first
    out[1::per] = line_items
    for j in range(m):
        out[2 + 2 * j::per] = [frags[j]] * k
        out[3 + 2 * j::per] = values[j::m]
    out[per - 1::per] = [tails[t] for t in tail_id.tolist()]
    return b"".join(out)
