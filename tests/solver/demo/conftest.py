"""Fixtures of the demo tests: the machine, the test piece, one demo run and one analysis (session
scope: the compensations run once for all tests)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from solver.api import bundled_machines, load_machine
from solver.demo.analysis import Analysis, analyse
from solver.demo.runner import DEMO_MACHINE, DEMO_OPTIONS, run_demo
from solver.demo.testpiece import PieceProgram, make_test_piece
from solver.machine import Machine
from tests.solver.demo.naive import NaiveDemo


@pytest.fixture(scope="session")
def machine_data() -> dict[str, Any]:
    return bundled_machines()[DEMO_MACHINE]


@pytest.fixture(scope="session")
def machine(machine_data: dict[str, Any]) -> Machine:
    return load_machine(machine_data)


@pytest.fixture(scope="session")
def naive(machine_data: dict[str, Any]) -> NaiveDemo:
    return NaiveDemo(machine_data)


@pytest.fixture(scope="session")
def piece(machine: Machine) -> PieceProgram:
    return make_test_piece(machine)


@pytest.fixture(scope="session")
def demo_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("demo")
    return out, run_demo(out)


@pytest.fixture(scope="session")
def analysis(piece: PieceProgram, machine: Machine) -> Analysis:
    groups = [(f.name, f.name, f.lines) for f in piece.features]
    return analyse(piece.program, machine, (), DEMO_OPTIONS, groups, five_component=True)
