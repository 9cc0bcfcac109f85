"""Comments vecomp reads or writes: the provenance comment and inline process directives.

Provenance: `(VECOMP-COMPENSATED version=0.1.0 machine=demo calibration=ab12 strategy=optimized)`
opens every compensated program; `read_program` refuses a program that carries one (anywhere)
unless forced, so no program is compensated twice.

Directive: a comment `(VECOMP PROCESS=face_milling)`, `(VECOMP PROCESS=flank_milling
CONE_AXIS=0,-0.5,0.866)` or `; VECOMP PROCESS=custom RELEVANT=EZV,EAV,EBV`, any case, with
KEY=VALUE pairs separated by blanks; keys are lower-cased, values kept as written. It applies
from its line on, until the next directive (the core interprets it).
"""

from __future__ import annotations

import re

from solver.errors import GcodeError

try:  # the compiled text helpers (solver/gcode/_text.c), None in an unbuilt source tree
    from solver.gcode import _text  # type: ignore[attr-defined]
except ImportError:  # pragma: no cover
    _text = None

PROVENANCE_TAG = "VECOMP-COMPENSATED"

_PROVENANCE_RE = re.compile(r"[(;][ \t]*VECOMP-COMPENSATED\b", re.I)
_DIRECTIVE_RE = re.compile(r"^[(;][ \t]*VECOMP[ \t]+(?P<body>[^)]*)\)?[ \t]*$", re.I)
_PAIR_RE = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)=(\S+)")
_SAFE_VALUE_RE = re.compile(r"[^\s()=;]+")


def make_provenance(version: str, machine: str, calibration_hash: str, strategy: str) -> str:
    """The provenance comment text (one line, no line ending) for the first output line."""
    fields = {"version": version, "machine": machine, "calibration": calibration_hash,
              "strategy": strategy}
    parts = []
    for key, value in fields.items():
        # Blanks and parentheses would end the comment or break KEY=VALUE parsing.
        safe = "_".join(_SAFE_VALUE_RE.findall(value)) or "-"
        parts.append(f"{key}={safe}")
    return f"({PROVENANCE_TAG} " + " ".join(parts) + ")"


def find_provenance(text: str, ascii_bytes: bytes | None = None) -> int | None:
    """1-based line of the first provenance comment in `text`, or None (`ascii_bytes`: the
    text encoded, when it is ASCII and already encoded)."""
    if text.isascii():
        raw = ascii_bytes if ascii_bytes is not None else text.encode("ascii")
        if _text is not None:
            # the same answer without a lowered copy of the whole text
            if not _text.contains_ci(raw, b"vecomp-compensated"):
                return None
        elif b"vecomp-compensated" not in raw.lower():
            return None  # (ASCII only: re.I also folds some non-ASCII letters to ASCII ones)
    m = _PROVENANCE_RE.search(text)
    if m is None:
        return None
    return text.count("\n", 0, m.start()) + 1


def parse_directive(comment: str, line: int, column: int) -> dict[str, str] | None:
    """KEY=VALUE params of a directive comment (with its `(`/`)` or `;`), or None if it is not
    one. A directive without PROCESS= is a GcodeError (a typo must not silently change relevance).
    """
    m = _DIRECTIVE_RE.match(comment)
    if m is None:
        return None
    params = {k.lower(): v for k, v in _PAIR_RE.findall(m.group("body"))}
    if "process" not in params:
        raise GcodeError("VECOMP directive without PROCESS=...", line=line, column=column)
    return params
