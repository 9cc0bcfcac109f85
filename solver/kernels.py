"""Which compiled kernels this installation has (`setup.py` builds them at install; without
one, the same computation runs in numpy, slower)."""

from __future__ import annotations

import importlib

#: the compiled extension modules, each with its numpy fallback beside its caller
MODULES = (
    "solver._chain",
    "solver.lp._basic",
    "solver.lp._svd",
    "solver.lp._bandqp",
    "solver.lp._chains",
    "solver.gcode._text",
)


def missing() -> list[str]:
    """The modules of MODULES that cannot be imported (empty when all were built)."""
    out = []
    for name in MODULES:
        try:
            importlib.import_module(name)
        except ImportError:
            out.append(name)
    return out


def describe() -> str:
    """`compiled`, or which kernels fall back to numpy."""
    gone = missing()
    return "compiled" if not gone else "numpy for " + ", ".join(gone) + " (not built)"
