"""Shared fixtures: the demo machine and random machines for property tests."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from solver.machine import Machine, machine_from_dict

DEMO_PATH = Path(__file__).resolve().parents[2] / "solver" / "data" / "demo-wCBXbZYt.json"


def demo_dict() -> dict[str, Any]:
    data: dict[str, Any] = json.loads(DEMO_PATH.read_text())
    return data


@pytest.fixture
def demo_machine() -> Machine:
    return machine_from_dict(demo_dict())


def random_machine_dict(rng: np.random.Generator, topology: str = "wCBXbZYt") -> dict[str, Any]:
    """A machine of `topology` with random pivots, directions, tool offset and errors."""
    from solver.topology import LINEAR_AXES, parse_topology

    topo = parse_topology(topology)
    axes: dict[str, Any] = {}
    errors: dict[str, Any] = {}
    for a in topo.axes:
        if a in LINEAR_AXES:
            axes[a] = {"min": -500, "max": 500, "resolution": 0.0001}
        else:
            axes[a] = {
                "min": -120,
                "max": 120,
                "resolution": 0.0001,
                "pivot": [float(v) for v in rng.uniform(-50, 50, 3)],
            }
        if rng.random() < 0.3:
            axes[a]["direction"] = int(rng.choice([-1, 1]))
        for d in "XYZ":
            errors[f"E{d}0{a}"] = float(rng.uniform(-0.02, 0.02))
        for d in "ABC":
            errors[f"E{d}0{a}"] = float(rng.uniform(-5e-5, 5e-5))
        lo, hi = axes[a]["min"], axes[a]["max"]
        errors[f"EZ{a}"] = {
            "positions": [lo, 0.0, hi],
            "values": [float(v) for v in rng.uniform(-0.005, 0.005, 3)],
        }
        errors[f"EA{a}"] = {"polynomial": [0.0, float(rng.uniform(-2e-8, 2e-8))]}
    return {
        "name": f"random-{topology}",
        "topology": topology,
        "axes": axes,
        "tool": {"offset": [float(v) for v in rng.uniform(-20, 20, 2)] + [-150.0]},
        "setup": {
            "translation": [float(v) for v in rng.uniform(-30, 30, 3)],
            "rotation": [float(v) for v in rng.uniform(-0.1, 0.1, 3)],
        },
        "errors": errors,
    }


def random_commands(rng: np.random.Generator, machine: Machine, n: int) -> np.ndarray:
    """(n, n_axes) commands in mm / deg well inside the travel."""
    lo, hi = machine.limits()
    lo = np.maximum(lo, -300.0)
    hi = np.minimum(hi, 300.0)
    return rng.uniform(lo * 0.8, hi * 0.8, (n, len(lo)))
