"""The list of compiled kernels: the one setup.py builds, and what the version line reports."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from solver import kernels


def test_modules_are_the_extensions_setup_builds() -> None:
    text = (Path(__file__).parents[2] / "setup.py").read_text()
    built = re.findall(r'Extension\(\s*"([\w.]+)"', text)
    assert sorted(built) == sorted(kernels.MODULES)


def test_all_built_here_and_a_missing_one_is_named(monkeypatch: pytest.MonkeyPatch) -> None:
    assert kernels.missing() == []
    assert kernels.describe() == "compiled"
    monkeypatch.setattr(kernels, "MODULES", (*kernels.MODULES, "solver._not_built"))
    assert kernels.missing() == ["solver._not_built"]
    assert kernels.describe() == "numpy for solver._not_built (not built)"
