"""`vecomp demo`: the seed paper's test piece compensated both ways, with files and figures.

Writes into the output directory: machine.json, test_piece.nc, test_piece.regular.nc,
test_piece.optimized.nc, report.json (the figures, mm and rad), report.html, and the report's
plots as standalone SVG files in figures/.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import IO, Any

import numpy as np

from solver.api import (
    CompensateOptions,
    Operation,
    bundled_machines,
    compensate_program,
    load_machine,
)
from solver.demo.analysis import FIVE_COMPONENTS, Analysis, analyse, group_stats, reduction
from solver.demo.report import ReportParts, render
from solver.demo.sweep import PAPER_POINT, SweepCase, ratio_sweep
from solver.demo.testpiece import PieceProgram, make_test_piece

DEMO_MACHINE = "demo-wCBXbZYt"
XML_PROLOGUE = '<?xml version="1.0" encoding="utf-8" standalone="no"?>\n'
# Idle axes may creep either way: with the default "monotone" the C axis, idle along the slot,
# could only creep one way, but the C correction that cancels EAV is ~ EAV / sin B and changes
# sign at B = 0, so the whole slot would be held uncompensable (report.json shows those figures
# too). Moving axes still never reverse (direction constraints stay on).
DEMO_OPTIONS = CompensateOptions(idle_axes="free")
# The B sweep plots the ratio a full cancellation needs (paper Figs. 3, 4): no compensability
# threshold, which in a compensation stops the points beyond it from being forced.
SWEEP_OPTIONS = replace(DEMO_OPTIONS, ratio_threshold=1e12)
PAPER = {"l1_reduction_up_to_percent": 75.0, "residual_at_b0_mrad": 0.013}
SWEEP_B = np.unique(np.concatenate([np.arange(-30.0, 120.0 + 1e-9, 1.0), [-0.5, 0.5]]))


def sweep_cases(cone_axis: tuple[float, float, float]) -> list[SweepCase]:
    """The curves of the B sweep: both regular readings and each feature's process."""
    return [
        SweepCase("regular (six, least squares)", None, "regular"),
        SweepCase("regular (five components)",
                  Operation("custom", relevant=FIVE_COMPONENTS), "optimized"),
        SweepCase("optimized face milling", Operation("face_milling"), "optimized"),
        SweepCase("optimized drilling", Operation("drilling"), "optimized"),
        SweepCase("optimized slot milling", Operation("slot_milling"), "optimized"),
        SweepCase("optimized flank milling (cone)",
                  Operation("flank_milling", cone_axis=cone_axis), "optimized"),
    ]  # fmt: skip


def _b0_point(an: Analysis, piece: PieceProgram) -> dict[str, Any]:
    """The slot's point at B = 0: flags, the EAV residual and the other relevant components."""
    slot = next(g for g in an.groups if g.name == "slot")
    b = an.commands[:, an.machine.axis_names.index("B")]
    i = int(np.flatnonzero(slot.mask & (np.abs(b) < 1e-9))[0])
    run = an.runs["optimized"]
    rel = an.relevant[i].copy()
    eav = 3
    rel[eav] = False
    return {
        "line": int(an.lines[i]),
        "flags": [f for f, v in run.outcome.flags.items() if v[i]],
        "error_EAV_rad": float(an.error_f[i, eav]),
        "residual_EAV_rad": float(run.residual_f[i, eav]),
        "residual_EAV_mrad": float(run.residual_f[i, eav] * 1e3),
        "other_relevant_residual_max": {
            "linear_mm": float(np.abs(run.residual_f[i, :3][rel[:3]]).max()),
            "angular_rad": float(np.abs(run.residual_f[i, 3:][rel[3:]]).max()),
        },
        "regular_residual_EAV_rad": float(an.runs["regular"].residual_f[i, eav]),
    }


def _away_from_pole(an: Analysis, working: np.ndarray) -> dict[str, Any]:
    """Optimized: the largest relevant residual over the working points outside the pole zone
    (those not flagged uncompensable), and the B range of the zone."""
    b = an.commands[:, an.machine.axis_names.index("B")]
    flagged = an.runs["optimized"].outcome.flags["uncompensable"] & working
    sel = working & ~flagged
    res = np.abs(an.runs["optimized"].residual_f[sel]) * an.relevant[sel]
    zone = b[flagged]
    return {
        "points": int(sel.sum()),
        "pole_zone_points": int(flagged.sum()),
        "pole_zone_B_deg": [float(zone.min()), float(zone.max())] if zone.size else None,
        "max_relevant_residual_linear_mm": float(res[:, :3].max()),
        "max_relevant_residual_angular_rad": float(res[:, 3:].max()),
    }


def _uncontrollable(an: Analysis, working: np.ndarray) -> dict[str, Any]:
    """What the regular readings leave: the six-component least squares leaves a rotation about
    u = (cos B, 0, sin B) (DCL), the one direction two rotary axes cannot produce; the
    five-component one leaves exactly ECV, the roll about the tool axis."""
    b = np.radians(an.commands[:, an.machine.axis_names.index("B")])
    u = np.column_stack([np.cos(b), np.zeros_like(b), np.sin(b)])
    out: dict[str, Any] = {}
    reg = an.runs["regular"].outcome.residual[working]
    along = np.einsum("ij,ij->i", reg[:, 3:], u[working])
    out["regular"] = {
        "max_abs_ECV_rad": float(np.abs(reg[:, 5]).max()),
        "max_abs_along_u_rad": float(np.abs(along).max()),
        "max_abs_off_u_rad": float(np.abs(reg[:, 3:] - along[:, None] * u[working]).max()),
        "max_abs_linear_mm": float(np.abs(reg[:, :3]).max()),
    }
    if "regular5" in an.runs:
        r5 = an.runs["regular5"].outcome
        ok = working & ~r5.flags["uncompensable"]
        res = r5.residual[ok]
        out["regular5"] = {
            "max_abs_ECV_rad": float(np.abs(res[:, 5]).max()),
            "max_abs_other_mm_rad": float(np.abs(res[:, :5]).max()),
        }
    return out


def findings(an: Analysis, piece: PieceProgram, default_flags: dict[str, Any]) -> dict[str, Any]:
    """The figures of report.json (mm and rad, percentages)."""
    features: dict[str, Any] = {}
    working = np.zeros(len(an.lines), dtype=bool)
    for g in an.groups:
        working |= g.mask
        stats = {k: group_stats(an, g, k) for k in an.runs}
        red = {}
        for base in ("regular", "regular5"):
            if base in stats:
                red[f"vs_{base}"] = {
                    q: reduction(stats[base][f"l1_{q}"], stats["optimized"][f"l1_{q}"])
                    for q in ("linear_mm", "rotary_rad", "weighted_mm")
                }
        f = piece.feature(g.name)
        features[g.name] = {"process": f.process, "tool": f.tool, "lines": list(f.lines),
                            **stats, "reduction_percent": red}  # fmt: skip
    return {
        "machine": an.machine.name,
        "options": {k: v for k, v in asdict(an.options).items() if not isinstance(v, dict)},
        "features": features,
        "slot_at_b0": _b0_point(an, piece),
        "away_from_pole": _away_from_pole(an, working),
        "uncontrollable_residual": _uncontrollable(an, working),
        "reversals_whole_program": {
            k: group_stats(an, _all(an), k)["reversals"] for k in an.runs
        },
        "default_options_optimized_flags": default_flags,
        "paper": PAPER,
    }


def _all(an: Analysis) -> Any:
    from solver.demo.analysis import Group

    return Group("all", "whole program", np.ones(len(an.lines), dtype=bool))


def _findings_html(fig: dict[str, Any]) -> str:
    """The measured figures next to the paper's."""
    rows = []
    for name in ("cone", "slot", "face", "holes"):
        f = fig["features"][name]
        for base, red in f["reduction_percent"].items():
            rows.append(
                f"<tr><td class=l>{name}</td><td class=l>optimized {base.replace('_', ' ')}</td>"
                + "".join(
                    f"<td>{'–' if red[q] is None else f'{round(red[q], 1) + 0.0:.1f} %'}</td>"
                    for q in ("linear_mm", "rotary_rad", "weighted_mm")
                )
                + "<td>up to 75 %</td></tr>"
            )
    b0 = fig["slot_at_b0"]
    return (
        "<table><tr><th class=l>feature</th><th class=l>l1 reduction (1 - optimized / "
        "baseline)</th><th>linear</th>"
        "<th>rotary</th><th>weighted</th><th>paper</th></tr>" + "".join(rows) + "</table>"
        f"<p>Slot at B = 0 (line {b0['line']}): flags {', '.join(b0['flags']) or 'none'}; EAV "
        f"left {b0['residual_EAV_mrad']:.4f} mrad (paper: about 0.013 mrad on its machine); "
        f"other relevant components left {b0['other_relevant_residual_max']['linear_mm']:.1e} mm"
        f" / {b0['other_relevant_residual_max']['angular_rad']:.1e} rad.</p>"
    )


def run_demo(out_dir: Path, stream: IO[str] | None = None) -> dict[str, Any]:
    """Generate, compensate and report the test piece into `out_dir` (created if needed).

    Returns the figures also written to report.json (mm, rad, percent; runtime in s) and
    prints a summary to `stream` (default stdout)."""
    start = time.perf_counter()
    stream = stream or sys.stdout
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    machine_data = bundled_machines()[DEMO_MACHINE]
    machine = load_machine(machine_data)
    piece = make_test_piece(machine)
    groups = [(f.name, f"{f.name}: {f.process}, {f.tool}", f.lines) for f in piece.features]
    an = analyse(piece.program, machine, (), DEMO_OPTIONS, groups, five_component=True)
    default = compensate_program(piece.program, machine, "optimized")
    assert default.outcome is not None
    flags = default.outcome.flags
    default_flags = {
        g.name: {k: int(v[g.mask].sum()) for k, v in flags.items() if v[g.mask].any()}
        for g in an.groups
    }
    cone_axis = piece.feature("cone").cone_axis
    assert cone_axis is not None
    cases = sweep_cases(cone_axis)
    sweep = ratio_sweep(machine_data, cases, SWEEP_B, "B", PAPER_POINT, SWEEP_OPTIONS)
    fig = findings(an, piece, default_flags)
    fig["sweep"] = {
        "B_deg": sweep.values.tolist(), "fixed": sweep.fixed, "widened_axes": sweep.widened,
        "cases": {
            lab: {"ratio_linear": _nan_list(sweep.ratio_linear[i]),
                  "ratio_angular": _nan_list(sweep.ratio_angular[i])}
            for i, lab in enumerate(sweep.labels)
        },
    }  # fmt: skip
    parts = ReportParts(
        title="vecomp demo: the test piece of Givi & Mayer (2015)",
        plotted=("cone", "slot"),
        sweep=sweep,
        sections=[("Measured against the paper", _findings_html(fig))],
        intro="<p>Four features on the demo machine, compensated with the regular strategy "
        "(six components, least squares), the paper's regular reading (tool position and tool "
        "axis, five components) and the optimized strategy (relevant components, minimum "
        "weighted 1-norm). Figures of the cone and the slot as in the paper's Figs. 10-13, the "
        "points nearest B = 0 as in its Tables 3, 4, and the B sweep of its Figs. 3, 4.</p>",
    )
    report = render(an, parts)
    (out_dir / "machine.json").write_text(json.dumps(machine_data, indent=2) + "\n")
    (out_dir / "test_piece.nc").write_text(piece.program)
    for key in ("regular", "optimized"):
        (out_dir / f"test_piece.{key}.nc").write_text(an.runs[key].compensation.program)
    fig["runtime_s"] = time.perf_counter() - start
    (out_dir / "report.json").write_text(json.dumps(fig, indent=2) + "\n")
    (out_dir / "report.html").write_text(report)
    # the report's plots as files too, for documents that cannot inline the HTML (the README)
    figures = out_dir / "figures"
    figures.mkdir(exist_ok=True)
    for name, svg in parts.figures.items():
        (figures / f"{name}.svg").write_text(XML_PROLOGUE + svg)
    _print_summary(fig, out_dir, stream)
    return fig


def _nan_list(a: np.ndarray) -> list[float | None]:
    return [None if not np.isfinite(v) else float(v) for v in a]


def _print_summary(fig: dict[str, Any], out_dir: Path, stream: IO[str]) -> None:
    p = lambda s: print(s, file=stream)  # noqa: E731
    p(f"vecomp demo: {fig['machine']}, test piece of Givi & Mayer (2015) -> {out_dir}")
    for name, f in fig["features"].items():
        reg, opt = f["regular"], f["optimized"]
        red = f["reduction_percent"]["vs_regular"]
        p(f"  {name:6s} {opt['points']:4d} points  l1 linear {reg['l1_linear_mm']:.4f} -> "
          f"{opt['l1_linear_mm']:.4f} mm ({_fmt(red['linear_mm'])}), rotary "
          f"{reg['l1_rotary_rad'] * 1e3:.4f} -> {opt['l1_rotary_rad'] * 1e3:.4f} mrad "
          f"({_fmt(red['rotary_rad'])}), weighted {_fmt(red['weighted_mm'])}; flagged "
          f"uncompensable {opt['flags']['uncompensable']}, "
          f"ratio_high {opt['flags']['ratio_high']}")  # fmt: skip
        r5 = f["reduction_percent"].get("vs_regular5")
        if r5:
            p(f"         vs five-component regular: linear {_fmt(r5['linear_mm'])}, rotary "
              f"{_fmt(r5['rotary_rad'])}, weighted {_fmt(r5['weighted_mm'])}")  # fmt: skip
    b0 = fig["slot_at_b0"]
    p(f"  slot at B = 0 (line {b0['line']}): {', '.join(b0['flags'])}; EAV left "
      f"{b0['residual_EAV_mrad']:.4f} mrad (paper: about {PAPER['residual_at_b0_mrad']} mrad)")
    p(f"  paper: up to {PAPER['l1_reduction_up_to_percent']:.0f} % less l1")
    p(f"  wrote machine.json, test_piece.nc, test_piece.regular.nc, test_piece.optimized.nc, "
      f"report.json, report.html in {fig['runtime_s']:.1f} s")


def _fmt(v: float | None) -> str:
    return "n/a" if v is None else f"{round(-v, 1) + 0.0:+.1f} %"
