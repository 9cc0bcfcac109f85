"""Compensation LP layer: per-point optimized corrections with direction constraints.

Per point k of a toolpath:  min sum_i w_i |delta_k,i|  s.t.  A_k delta_k = b_k,  bounds; the
direction constraints (`solver.lp.direction`) couple consecutive points. Where the equations
cannot be met (rank-deficient A_k at a kinematic singularity, or binding bounds / direction
rules) the relaxed problem is solved lexicographically: first the smallest scaled residual
||row_scale * (A delta - b)||_2 (summed over a window), then the smallest weighted 1-norm among
its minimizers. That is reported per point in LPSolution.status, never raised.

Design: an exact vectorized fast path (`fastpath`), a sparse general solver for the few points
where an inequality binds (`window`, `driver`) and interchangeable backends (`backends`).
"""

from solver.lp.backends import BACKENDS
from solver.lp.driver import solve
from solver.lp.local import LocalSolution, solve_local
from solver.lp.problem import CompensationLP, LPSolution

__all__ = ["BACKENDS", "CompensationLP", "LPSolution", "LocalSolution", "solve", "solve_local"]
