"""Run LinuxCNC's standalone interpreter `rs274 -g` and collect its motion end points (mm)."""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

RS274 = shutil.which("rs274")
_CALL_RE = re.compile(r"^\s*\d+\s+N\S*\s+([A-Z_0-9]+)\((.*)\)\s*$")
_MOTIONS = ("STRAIGHT_TRAVERSE", "STRAIGHT_FEED", "ARC_FEED")
MM_PER_INCH = 25.4


@dataclass
class Rs274Run:
    """`ok` False when rs274 rejected the program; `points` (M, 6) X Y Z A B C machine
    coordinates in mm / deg; `calls` the motion call names; `inch` whether any motion was
    printed in inches (its 4-decimal print resolution is then 0.0001 inch); `tool` (M, 3) the
    tool length offset in effect at each motion (mm), which rs274 subtracts from what it prints."""

    ok: bool
    points: np.ndarray
    calls: list[str]
    inch: bool
    error: str
    tool: np.ndarray


def run_rs274(text: str, timeout: float = 60.0) -> Rs274Run:
    """rs274 -g on `text`; offsets it reports (G5x, G92) are added so points are machine
    coordinates, as vecomp's positions are; lengths converted to mm."""
    assert RS274 is not None, "rs274 (Debian package linuxcnc-uspace) is not installed"
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "prog.ngc"
        path.write_bytes(text.encode("utf-8", "surrogateescape"))
        # Tools of zero length: vecomp takes tool offsets from the machine description, so
        # G43 must not shift rs274's program coordinates (its built-in table has lengths).
        table = Path(tmp) / "zero.tbl"
        table.write_text("".join(f"T{t} P{t} Z0 D0 ;\n" for t in range(1, 100)))
        proc = subprocess.run([RS274, "-t", str(table), "-g", str(path)], capture_output=True,
                              timeout=timeout,
                              stdin=subprocess.DEVNULL, cwd=tmp)
    out = proc.stdout.decode("utf-8", "replace")
    scale = 1.0
    inch = False
    plane = "XY"
    g5x = np.zeros(6)
    g92 = np.zeros(6)
    tlo = np.zeros(3)
    tools: list[np.ndarray] = []
    pts: list[np.ndarray] = []
    calls: list[str] = []
    lin = np.array([1, 1, 1, 0, 0, 0], dtype=float)
    for raw in out.splitlines():
        m = _CALL_RE.match(raw)
        if m is None:
            continue
        name, args = m.group(1), m.group(2)
        if name == "USE_LENGTH_UNITS":
            scale = MM_PER_INCH if "INCHES" in args else 1.0
            continue
        if name == "SELECT_PLANE":
            plane = args.rsplit("_", 1)[-1]
            continue
        if name == "USE_TOOL_LENGTH_OFFSET":
            tlo = np.array([float(x) for x in args.replace(",", " ").split()[:3]]) * scale
            continue
        if name not in _MOTIONS and name not in ("SET_G5X_OFFSET", "SET_G92_OFFSET"):
            continue
        nums = [float(x) for x in args.split(",")]
        if name == "SET_G5X_OFFSET":
            g5x = np.array(nums[1:7])
            continue
        if name == "SET_G92_OFFSET":
            g92 = np.array(nums[:6])
            continue
        if name == "ARC_FEED":
            e1, e2, _c1, _c2, _rot, ax, a, b, c = nums[:9]
            xyz = {"XY": (e1, e2, ax), "XZ": (e2, ax, e1), "YZ": (ax, e1, e2)}[plane]
            p = np.array([*xyz, a, b, c])
        else:
            p = np.array(nums[:6])
        p = p + g5x + g92
        # Lengths (not angles) are printed in the current program units.
        p = p * np.where(lin > 0, scale, 1.0)
        inch = inch or scale != 1.0
        pts.append(p)
        tools.append(tlo)
        calls.append(name)
    err = proc.stderr.decode("utf-8", "replace").replace("executing", "").strip()
    return Rs274Run(proc.returncode == 0, np.array(pts).reshape(-1, 6), calls, inch, err,
                    np.array(tools).reshape(-1, 3))
