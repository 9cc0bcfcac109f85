"""Circular-arc geometry of G2/G3 in the active plane: centers, sweep, chords, kept-arc fix-up.

All coordinates are plane coordinates (u, v) = (first, second) plane axis in mm: G17 (X, Y),
G18 (Z, X), G19 (Y, Z). In those coordinates G2 turns clockwise, as seen from the plane normal.
"""

from __future__ import annotations

import math

import numpy as np

from solver.errors import GcodeError

#: LinuxCNC's arc end-radius tolerances (interp_arc.cc): absolute 0.002 mm (0.0002 inch after
#: conversion differs slightly; we use the mm value) *and* relative 0.1 % must both be exceeded.
RADIUS_ABS_TOL_MM = 0.002
RADIUS_REL_TOL = 0.001


def center_from_ijk(
    start: tuple[float, float], end: tuple[float, float], center: tuple[float, float],
    line: int, abs_tol: float = RADIUS_ABS_TOL_MM,
) -> tuple[float, float]:
    """Validate a center-format arc: start and end radius must agree (LinuxCNC's rule)."""
    r1 = math.hypot(start[0] - center[0], start[1] - center[1])
    r2 = math.hypot(end[0] - center[0], end[1] - center[1])
    if r1 == 0.0:
        raise GcodeError("arc radius is zero (center equals start point)", line=line)
    if abs(r1 - r2) > abs_tol and abs(r1 - r2) > RADIUS_REL_TOL * r1:
        raise GcodeError(
            f"radius to end of arc ({r2:.4f} mm) differs from radius to start ({r1:.4f} mm)",
            line=line,
        )
    return center


def center_from_radius(
    start: tuple[float, float], end: tuple[float, float], radius: float, cw: bool, line: int
) -> tuple[float, float]:
    """Center of an R-format arc (R > 0: at most a half circle, R < 0: more), LinuxCNC's rule."""
    dx, dy = end[0] - start[0], end[1] - start[1]
    d = math.hypot(dx, dy)
    if d == 0.0:
        raise GcodeError("R-format arc with identical start and end point", line=line)
    half = d / 2.0
    r = abs(radius)
    if r < half:
        if half - r > RADIUS_ABS_TOL_MM:
            raise GcodeError(f"arc radius {r:.4f} mm too small to reach the end point", line=line)
        r = half
    h = math.sqrt(max(r * r - half * half, 0.0))
    theta = math.atan2(dy, dx)
    turn = -1 if cw else 1
    theta += math.pi / 2 if (turn > 0) == (radius > 0) else -math.pi / 2
    return (start[0] + dx / 2 + h * math.cos(theta), start[1] + dy / 2 + h * math.sin(theta))


def sweep(
    start: tuple[float, float], end: tuple[float, float], center: tuple[float, float],
    cw: bool, turns: int,
) -> float:
    """Signed swept angle (rad, negative for G2) from start to end about center, with P turns.

    Equal start and end angle is a full circle, as in LinuxCNC."""
    a0 = math.atan2(start[1] - center[1], start[0] - center[0])
    a1 = math.atan2(end[1] - center[1], end[0] - center[0])
    if cw:
        s = a1 - a0
        while s >= -1e-12:
            s -= 2 * math.pi
    else:
        s = a1 - a0
        while s <= 1e-12:
            s += 2 * math.pi
    # Near-coincident angles that are really 2*pi apart are full circles either way.
    extra = max(turns, 1) - 1
    return s + (-1 if cw else 1) * 2 * math.pi * extra


def chord_count_real(radius: float, angle: float, tolerance: float) -> float:
    """Chords (unrounded) so that the sagitta `r (1 - cos(phi/2))` stays within `tolerance`."""
    if radius <= tolerance:
        return abs(angle) / (math.pi / 2)
    max_phi = 2 * math.acos(1 - tolerance / radius)
    return abs(angle) / max_phi if max_phi > 0 else math.inf


def chord_count(radius: float, angle: float, tolerance: float) -> int:
    """Chords needed so that the sagitta `r (1 - cos(phi/2))` stays within `tolerance` (mm)."""
    return max(1, math.ceil(chord_count_real(radius, angle, tolerance) - 1e-9))


def arc_points(
    start: np.ndarray, end: np.ndarray, plane: tuple[int, int], center: tuple[float, float],
    angle: float, fractions: np.ndarray,
) -> np.ndarray:
    """Points of the arc at `fractions` (k,) of the sweep: (k, n) machine positions.

    Plane coordinates follow the circle (with the radius interpolated linearly from start to
    end, as LinuxCNC's spiral-tolerant arcs do); every other axis moves linearly (helix)."""
    i, j = plane
    r0 = math.hypot(start[i] - center[0], start[j] - center[1])
    r1 = math.hypot(end[i] - center[0], end[j] - center[1])
    a0 = math.atan2(start[j] - center[1], start[i] - center[0])
    t = fractions[:, None]
    pts = start[None, :] + t * (end - start)[None, :]
    ang = a0 + fractions * angle
    rad = r0 + fractions * (r1 - r0)
    pts[:, i] = center[0] + rad * np.cos(ang)
    pts[:, j] = center[1] + rad * np.sin(ang)
    pts[-1] = end if fractions[-1] == 1.0 else pts[-1]
    return pts


def kept_center(
    start: tuple[float, float], end: tuple[float, float], guess: tuple[float, float]
) -> tuple[float, float]:
    """The point of the perpendicular bisector of start-end nearest to `guess`: the center of the
    corrected arc, equidistant from both corrected end points, closest to the moved center."""
    mx, my = (start[0] + end[0]) / 2, (start[1] + end[1]) / 2
    dx, dy = end[0] - start[0], end[1] - start[1]
    d = math.hypot(dx, dy)
    if d < 1e-12:
        return guess  # full circle: any center is equidistant
    ux, uy = -dy / d, dx / d
    k = (guess[0] - mx) * ux + (guess[1] - my) * uy
    return (mx + k * ux, my + k * uy)
