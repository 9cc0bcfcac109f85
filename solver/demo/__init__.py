"""The seed paper's test piece reproduced, and the comparison report for any program.

    run_demo(out_dir)                      # vecomp demo -o DIR: files, and the figures (dict)
    report_html(program, machine, ...)     # vecomp report / POST /v1/report: HTML text

Modules: inverse (closed-form post-processor of wCBXbZYt), testpiece (the G-code), analysis
(both strategies per group of points), sweep (ratios against B), plots (SVG), report (HTML),
runner (the demo).
"""

from __future__ import annotations

from solver.demo.inverse import inverse_kinematics
from solver.demo.report import report_html
from solver.demo.runner import run_demo
from solver.demo.testpiece import make_test_piece

__all__ = ["inverse_kinematics", "make_test_piece", "report_html", "run_demo"]
