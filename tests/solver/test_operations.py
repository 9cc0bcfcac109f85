"""Process assignment by inline directives: against a line-by-line reading of the rule."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from solver.operations import assign_processes

PROCESSES = ("face_milling", "drilling", "slot_milling", "all")


def _expected(n_lines: int, directives: list[tuple[int, dict[str, str]]]) -> list[str]:
    """Per line 0..n_lines + 1: the process of the last directive at or before it (directives
    on one line: the last given), else `all`."""
    out = []
    for line in range(n_lines + 2):
        name = "all"
        for at, params in sorted(directives, key=lambda d: d[0]):
            if at <= line:
                name = params["process"]
        out.append(name)
    return out


@settings(max_examples=200, deadline=None)
@given(
    n_lines=st.integers(1, 60),
    raw=st.lists(st.tuples(st.integers(1, 60), st.sampled_from(PROCESSES)), max_size=12),
    data=st.data(),
)
def test_directives_hold_until_the_next_one(
    n_lines: int, raw: list[tuple[int, str]], data: st.DataObject
) -> None:
    directives = [(min(line, n_lines), {"process": name}) for line, name in raw]
    point_lines = data.draw(st.lists(st.integers(1, n_lines), min_size=1, max_size=30))
    processes, index = assign_processes(point_lines, n_lines, (), directives)
    got = [processes[i].name for i in index]
    want = _expected(n_lines, directives)
    assert got == [want[line] for line in point_lines]


def test_many_directives_on_a_long_program() -> None:
    """3,000 directives over 300,000 lines: each line gets its own stretch's process."""
    n_lines = 300_000
    directives = [(1 + 100 * j, {"process": PROCESSES[j % 3]}) for j in range(3000)]
    lines = list(range(1, n_lines + 1, 37))
    processes, index = assign_processes(lines, n_lines, (), directives)
    got = [processes[i].name for i in index]
    assert got == [PROCESSES[((line - 1) // 100) % 3] for line in lines]
