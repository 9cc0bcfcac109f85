"""Topology strings: the serial chain from the workpiece through the base to the tool.

`wCBXbZYt`: letters after `w` are workpiece-branch axes from the workpiece towards the base, `b`
(or `f`) is the base, letters after it are tool-branch axes from the base towards the tool, `t`.
Case is ignored where unambiguous: an all-upper-case string with more than one `B` that could be
the base (`WCBXBZYT`) is rejected rather than guessed.
"""

from __future__ import annotations

from dataclasses import dataclass

from solver.errors import MachineError

LINEAR_AXES = ("X", "Y", "Z")
ROTARY_AXES = ("A", "B", "C")
CANONICAL_ORDER = LINEAR_AXES + ROTARY_AXES


@dataclass(frozen=True)
class Topology:
    """A parsed topology.

    `workpiece_from_base`: workpiece-branch axes ordered from the base outwards (the order of the
    product T_bw); `tool_from_base`: tool-branch axes from the base outwards; `axes`: all axis
    letters in canonical order X, Y, Z, A, B, C (the column order of Jacobians and arrays).
    """

    text: str
    workpiece_from_base: tuple[str, ...]
    tool_from_base: tuple[str, ...]

    @property
    def axes(self) -> tuple[str, ...]:
        present = set(self.workpiece_from_base) | set(self.tool_from_base)
        return tuple(a for a in CANONICAL_ORDER if a in present)

    def branch(self, axis: str) -> str:
        """'workpiece' or 'tool'."""
        return "workpiece" if axis in self.workpiece_from_base else "tool"


def _split(body: str, base_index: int, original: str) -> Topology:
    wp = body[:base_index].upper()
    tool = body[base_index + 1 :].upper()
    letters = wp + tool
    for ch in letters:
        if ch not in CANONICAL_ORDER:
            raise MachineError(
                f"topology {original!r}: {ch!r} is not an axis letter (X, Y, Z, A, B, C)"
            )
    for ch in set(letters):
        if letters.count(ch) > 1:
            raise MachineError(f"topology {original!r}: axis {ch} appears more than once")
    if not letters:
        raise MachineError(f"topology {original!r}: no axes between w and t")
    n_lin = sum(ch in LINEAR_AXES for ch in letters)
    n_rot = len(letters) - n_lin
    if n_lin > 3 or n_rot > 3:
        raise MachineError(f"topology {original!r}: at most 3 linear and 3 rotary axes")
    normal = "w" + wp + "b" + tool + "t"
    return Topology(normal, tuple(reversed(wp)), tuple(tool))


def parse_topology(text: str) -> Topology:
    """Parse a topology string such as `wCBXbZYt`; raises MachineError saying what is wrong."""
    if not isinstance(text, str) or not text.strip():
        raise MachineError("topology must be a non-empty string such as 'wCBXbZYt'")
    original = text
    s = text.strip()
    if s[0] not in "wW":
        raise MachineError(f"topology {original!r}: must start with 'w' (the workpiece)")
    if s[-1] not in "tT":
        raise MachineError(f"topology {original!r}: must end with 't' (the tool)")
    body = s[1:-1]
    explicit = [i for i, ch in enumerate(body) if ch in "fF"]
    if not explicit:
        explicit = [i for i, ch in enumerate(body) if ch == "b"]
    if len(explicit) > 1:
        raise MachineError(f"topology {original!r}: more than one base marker ('b' or 'f')")
    if explicit:
        return _split(body, explicit[0], original)
    candidates = [i for i, ch in enumerate(body) if ch == "B"]
    if not candidates:
        raise MachineError(f"topology {original!r}: no base marker ('b' or 'f') between w and t")
    valid: list[Topology] = []
    reasons: list[str] = []
    for i in candidates:
        try:
            valid.append(_split(body, i, original))
        except MachineError as exc:
            reasons.append(str(exc))
    if len(valid) == 1:
        return valid[0]
    if not valid:
        raise MachineError(reasons[0])
    raise MachineError(
        f"topology {original!r} is ambiguous: more than one 'B' could be the base; "
        "write the base as lower-case 'b' or as 'f'"
    )
