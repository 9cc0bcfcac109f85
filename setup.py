"""Build of the compiled kernels (everything else is in pyproject.toml).

-ffp-contract=off: no fused multiply-add, so each operation rounds as numpy's does (the numpy
implementation is the tests' reference).
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "solver._chain",
            ["solver/_chain.c"],
            extra_compile_args=["-O2", "-ffp-contract=off", "-std=c99"],
        ),
        Extension("solver.lp._basic", ["solver/lp/_basic.c"], extra_compile_args=["-O2"]),
        Extension("solver.lp._svd", ["solver/lp/_svd.c"], extra_compile_args=["-O2"]),
        Extension("solver.lp._bandqp", ["solver/lp/_bandqp.c"], extra_compile_args=["-O2"]),
        Extension("solver.lp._chains", ["solver/lp/_chains.c"],
                  extra_compile_args=["-O2", "-ffp-contract=off"]),
        Extension("solver.gcode._text", ["solver/gcode/_text.c"],
                  extra_compile_args=["-O2", "-ffp-contract=off"]),
    ]
)
