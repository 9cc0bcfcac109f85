"""report_html on programs other than the test piece, and the pieces it is built from."""

from __future__ import annotations

import copy
import re
from typing import Any

import numpy as np
import pytest

from solver.api import CompensateOptions, Operation, load_machine
from solver.demo import report_html
from solver.demo.analysis import analyse, pole_measure, reversals
from solver.demo.plots import Series, line_plot
from solver.demo.sweep import widened_machine
from solver.machine import Machine

PROGRAM = """G21 G90 G94
G0 X10. Y20. Z50. B20. C0.
G1 Z10. F500.
G1 X30. Y25. B10. C10.
G1 X40. Y30. B0. C20.
G1 X50. Y35. B-5. C30.
G0 Z50.
G0 X0. Y0. B45. C90.
G1 Z5. F300.
G1 X20. Y-10. C100.
"""


def test_report_for_any_program(machine: Machine) -> None:
    html = report_html(PROGRAM, machine)
    assert html.startswith("<!DOCTYPE html>") and html.rstrip().endswith("</html>")
    # one group (all points are process `all`): ratios and both l1 plots
    assert html.count("<svg") == 3
    assert "regular (six components" in html and "optimized (relevant" in html
    assert "src=" not in html and "<script" not in html


def test_report_with_operations_and_options(machine: Machine) -> None:
    ops = [Operation("slot_milling", lines=(3, 6)),
           Operation("flank_milling", lines=(9, 10), cone_axis=(0.0, 0.0, 1.0))]  # fmt: skip
    html = report_html(PROGRAM, machine, ops, CompensateOptions(idle_axes="free"))
    labels = re.findall(r"<h3>([^<]*)</h3>", html)
    assert any("slot_milling" in lab for lab in labels)
    assert any("flank_milling" in lab for lab in labels)
    assert "idle axes free" in html
    # the B = 0 point of the slot operation is among the points nearest the pole
    assert "B0.000" in html


def test_report_on_a_three_axis_machine(machine_data: dict[str, Any]) -> None:
    data = copy.deepcopy(machine_data)
    data["topology"] = "wXbZYt"
    for a in ("B", "C"):
        data["axes"].pop(a)
    data["errors"] = {k: v for k, v in data["errors"].items() if k[-1] in "XYZ"}
    m = load_machine(data)
    html = report_html("G21 G90\nG0 X0 Y0 Z0\nG1 X10. Y5. F100.\nG1 X20. Z-5.\n", m)
    assert html.count("<svg") == 3
    assert pole_measure(m, np.zeros((2, 3))).tolist() == [0.0, 0.0]


def test_labels_are_escaped(machine: Machine) -> None:
    # group labels carry process names only; a custom relevance still renders as text
    ops = [Operation("custom", relevant=("EZV", "EAV"))]
    html = report_html(PROGRAM, machine, ops)
    assert "custom" in html and "<custom" not in html


def test_pole_measure_is_sin_b(machine: Machine) -> None:
    b = np.array([-30.0, -1.0, 0.0, 2.0, 45.0, 90.0, 120.0])
    q = np.column_stack([np.full((7, 3), 50.0), b, np.full(7, 30.0)])
    np.testing.assert_allclose(pole_measure(machine, q), np.abs(np.sin(np.radians(b))),
                               atol=1e-12)  # fmt: skip


def test_reversals() -> None:
    nominal = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    corrected = nominal + np.array([[0.0, 0.0], [0.0, 0.1], [-1.5, -0.1]])
    rev = reversals(nominal, corrected)
    # axis 0 moves +1 then -0.5 after correction: reversed; axis 1 is idle: nothing to reverse
    assert rev.tolist() == [[False, False], [True, False]]


def test_analysis_groups_follow_the_processes(machine: Machine) -> None:
    ops = [Operation("face_milling", lines=(3, 4))]
    an = analyse(PROGRAM, machine, ops)
    names = [g.label for g in an.groups]
    assert names[0].endswith(": all") and "face_milling" in names[1]
    assert sum(int(g.mask.sum()) for g in an.groups) == len(an.lines)


def test_widened_machine(machine_data: dict[str, Any]) -> None:
    m, changed = widened_machine(machine_data, {"Z": (300.0, 300.0), "X": (100.0, 100.0)})
    assert changed == ["Z"] and m.axes["Z"].maximum > 300.0 and m.axes["X"].maximum == 400.0


def test_svg_is_inline_and_reproducible() -> None:
    x = np.arange(5.0)
    series = [Series("a", x + 1), Series("b", x * np.nan)]
    one = line_plot("t <&>", x, "x", "y", series, log=True)
    two = line_plot("t <&>", x, "x", "y", series, log=True)
    assert one.startswith("<svg") and one == two
    assert "<?xml" not in one and "t &lt;&amp;&gt;" in one


@pytest.mark.parametrize("log", [True, False])
def test_plot_with_overlay(log: bool) -> None:
    x = np.arange(10.0)
    svg = line_plot("p", x, "x", "y", [Series("a", x)], log=log, hline=(2.0, "thr"),
                    overlay=("B (deg)", x * 2))  # fmt: skip
    assert "B (deg)" in svg and "thr" in svg


def test_plots_from_several_threads() -> None:
    from concurrent.futures import ThreadPoolExecutor

    x = np.arange(20.0)

    def draw(i: int) -> str:
        return line_plot(f"p{i}", x, "x", "y", [Series("a", x + i)], log=True)

    with ThreadPoolExecutor(4) as pool:
        svgs = list(pool.map(draw, range(8)))
    assert all(s == draw(i) for i, s in enumerate(svgs))  # same bytes as drawn alone


def test_envelope_keeps_spikes() -> None:
    from solver.demo.plots import envelope

    x = np.arange(10_000.0)
    y = np.ones_like(x)
    y[1234] = 99.0
    y[5000:5010] = np.nan
    xs, ys = envelope(x, y, 100)
    assert len(xs) == 100 and ys.max() == 99.0 and not np.isnan(ys).any()
    short = envelope(x[:50], y[:50], 100)
    assert np.array_equal(short[1], y[:50])


def test_report_of_an_empty_program(machine: Machine) -> None:
    html = report_html("G21\n(nothing to do)\n", machine)
    assert "no programmed points" in html and "<svg" not in html
