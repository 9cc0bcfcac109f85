"""Machine model validation: topologies, axes, calibration names, values and tables."""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from solver.calibration import CalibrationLimits, valid_names
from solver.errors import CalibrationError, MachineError
from solver.machine import machine_from_dict
from solver.topology import parse_topology
from tests.solver.conftest import demo_dict


@pytest.mark.parametrize(
    ("text", "wp", "tool"),
    [
        ("wCBXbZYt", ("X", "B", "C"), ("Z", "Y")),
        ("wCAYbXZt", ("Y", "A", "C"), ("X", "Z")),
        ("wXYbZt", ("Y", "X"), ("Z",)),
        ("wbXYZBCt", (), ("X", "Y", "Z", "B", "C")),
        ("WXYBZT", ("Y", "X"), ("Z",)),
        ("wcbxfzyt", ("X", "B", "C"), ("Z", "Y")),
    ],
)
def test_topologies(text: str, wp: tuple[str, ...], tool: tuple[str, ...]) -> None:
    topo = parse_topology(text)
    assert topo.workpiece_from_base == wp
    assert topo.tool_from_base == tool


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("CBXbZYt", "start with 'w'"),
        ("wCBXbZY", "end with 't'"),
        ("wCXZYt", "no base marker"),
        ("wCBXbZXt", "more than once"),
        ("wCBQbZYt", "not an axis letter"),
        ("WCBXBZYT", "ambiguous"),
        ("wbt", "no axes"),
        ("wXbYbZt", "more than one base"),
        ("", "non-empty"),
    ],
)
def test_bad_topologies(text: str, message: str) -> None:
    with pytest.raises(MachineError, match=message):
        parse_topology(text)


def test_demo_machine_loads() -> None:
    m = machine_from_dict(demo_dict())
    assert m.axis_names == ("X", "Y", "Z", "B", "C")
    assert m.axes["X"].direction == -1 and m.axes["Z"].direction == 1
    assert m.calibration.location["B"][0] == pytest.approx(0.012)


def _with_errors(errors: dict[str, Any]) -> dict[str, Any]:
    d = demo_dict()
    d["errors"] = errors
    return d


def test_names_with_and_without_e_are_the_same() -> None:
    a = machine_from_dict(_with_errors({"EX0C": 0.01, "EZX": 0.002}))
    b = machine_from_dict(_with_errors({"X0C": 0.01, "zx": 0.002}))
    np.testing.assert_array_equal(a.calibration.location["C"], b.calibration.location["C"])
    q = np.array([1.0, 2.0])
    np.testing.assert_array_equal(
        a.calibration.component_errors("X", q)[0], b.calibration.component_errors("X", q)[0]
    )


def test_unknown_name_lists_valid_names() -> None:
    with pytest.raises(CalibrationError) as exc:
        machine_from_dict(_with_errors({"EX0A": 0.01}))
    assert "EX0A" in str(exc.value)
    for name in valid_names(("X", "Y", "Z", "B", "C"))[:5]:
        assert name in str(exc.value)


def test_duplicate_name_rejected() -> None:
    with pytest.raises(CalibrationError, match="twice"):
        machine_from_dict(_with_errors({"EX0C": 0.01, "X0C": 0.01}))


@pytest.mark.parametrize(
    ("errors", "message"),
    [
        ({"EX0C": math.nan}, "finite"),
        ({"EX0C": math.inf}, "finite"),
        ({"EX0C": "0.1"}, "number"),
        ({"EX0C": 2.0}, "plausible"),
        ({"EA0C": 0.5}, "radians"),
        ({"EZX": {"positions": [0, 0, 1], "values": [0, 0, 0]}}, "increasing"),
        ({"EZX": {"positions": [0, 1], "values": [0]}}, "values"),
        ({"EZX": {"positions": [0], "values": [0]}}, "at least 2"),
        ({"EZX": {"positions": [0, 1], "values": [0, 3.0]}}, "plausible"),
        ({"EZX": {"polynomial": [0, 0.01]}}, "plausible"),
        ({"EZX": {"positions": [0, 1], "values": [0, 0], "interp": "x"}}, "unknown field"),
        ({"EZX": [1, 2]}, "expected a number"),
        ({"EZX": {"positions": [0, 360], "values": [0, 0], "periodic": True}}, "rotary"),
    ],
)
def test_bad_calibrations(errors: dict[str, Any], message: str) -> None:
    with pytest.raises(CalibrationError, match=message):
        machine_from_dict(_with_errors(errors))


def test_limits_are_configurable() -> None:
    d = _with_errors({"EX0C": 2.0})
    m = machine_from_dict(d, CalibrationLimits(max_translation=5.0))
    assert m.calibration.location["C"][0] == 2.0


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d["axes"].pop("B"), "no entry for axis B"),
        (lambda d: d["axes"].update(A={"min": 0, "max": 1}), "not in topology"),
        (lambda d: d["axes"]["X"].update(min=10, max=-10), "must be below"),
        (lambda d: d["axes"]["X"].update(resolution=0), "positive"),
        (lambda d: d["axes"]["X"].update(direction=2), "direction"),
        (lambda d: d["axes"]["X"].update(pivot=[0, 0, 0]), "only rotary"),
        (lambda d: d["axes"]["B"].update(pivot=[0, 0]), "list of 3"),
        (lambda d: d["axes"]["X"].update(min=math.nan), "finite"),
        (lambda d: d["axes"]["X"].pop("max"), "required"),
        (lambda d: d.update(tool={"offset": [0, 0]}), "list of 3"),
        (lambda d: d.update(colour="red"), "unknown field"),
        (lambda d: d.pop("topology"), "required"),
    ],
)
def test_bad_machines(mutate: Any, message: str) -> None:
    d = copy.deepcopy(demo_dict())
    mutate(d)
    with pytest.raises(MachineError, match=message):
        machine_from_dict(d)


def test_table_interpolation_linear_and_clamped() -> None:
    m = machine_from_dict(
        _with_errors({"EZX": {"positions": [-100, 0, 100], "values": [0.0, 0.004, 0.002]}})
    )
    vals, outside = m.calibration.component_errors("X", np.array([-50.0, 50.0, 200.0]))
    np.testing.assert_allclose(vals[:, 2], [0.002, 0.003, 0.002])
    assert outside.tolist() == [False, False, True]


def test_polynomial_and_periodic_table() -> None:
    m = machine_from_dict(
        _with_errors(
            {
                "EZX": {"polynomial": [1e-3, 2e-6, 3e-9]},
                "ECC": {"positions": [0, 180, 360], "values": [0, 1e-5, 0], "periodic": True},
            }
        )
    )
    x = np.array([10.0, -20.0])
    vals, _ = m.calibration.component_errors("X", x)
    np.testing.assert_allclose(vals[:, 2], 1e-3 + 2e-6 * x + 3e-9 * x**2)
    c_vals, outside = m.calibration.component_errors("C", np.array([90.0, 450.0, -270.0]))
    np.testing.assert_allclose(c_vals[:, 5], [5e-6, 5e-6, 5e-6])
    assert not outside.any()


@given(st.text(max_size=12))
@settings(max_examples=200, deadline=None)
def test_any_topology_text_parses_or_raises_machine_error(text: str) -> None:
    try:
        topo = parse_topology(text)
    except MachineError:
        return
    assert 1 <= len(topo.axes) <= 6


def test_calibration_digest_ignores_spelling() -> None:
    table_a = {"positions": [-1, 1], "values": [0, 0]}
    table_b = {"positions": [-1.0, 1], "values": [0.0, 0]}
    a = machine_from_dict(_with_errors({"EX0C": 1, "EZX": table_a}))
    b = machine_from_dict(_with_errors({"x0c": 1.0, "ZX": table_b}))
    c = machine_from_dict(_with_errors({"EX0C": 0.5}))
    assert a.calibration.digest() == b.calibration.digest() != c.calibration.digest()
