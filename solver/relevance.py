"""Relevance (seed paper Table 1): feature frames and filtration matrices per process.

A process keeps some components of the error twist expressed in its feature frame f. The frame is
given in the DCL (tool) frame by a rotation R whose rows are i_f, j_f, k_f; H = blockdiag(R, R)
maps a DCL twist to the feature frame and F keeps the relevant rows.

Processes: `face_milling` (EZV, EAV, EBV), `drilling` (EXV..EBV), `slot_milling` (EYV, EZV, EAV,
EBV; optionally with i_f along the local feed direction), `flank_milling` (EZV, EBV, ECV in the
cone frame of the seed's eq. 21-25), `all` (six components) and `custom`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from solver.errors import ProcessError
from solver.transforms import Array

COMPONENTS = ("EXV", "EYV", "EZV", "EAV", "EBV", "ECV")

PROCESS_RELEVANCE: dict[str, tuple[str, ...]] = {
    "face_milling": ("EZV", "EAV", "EBV"),
    "drilling": ("EXV", "EYV", "EZV", "EAV", "EBV"),
    "slot_milling": ("EYV", "EZV", "EAV", "EBV"),
    "flank_milling": ("EZV", "EBV", "ECV"),
    "all": COMPONENTS,
}
PROCESS_DESCRIPTIONS = {
    "face_milling": "Face milling with a flat-end mill: the depth and the two tilts of the tool "
    "axis matter (tool frame).",
    "drilling": "Drilling with a twist drill: every component but the rotation about the drill "
    "axis (tool frame).",
    "slot_milling": "Slot / curve milling with a ball-end mill: all but the error along the feed "
    "and the rotation about the tool axis (tool frame, or x along the feed with feed_frame).",
    "flank_milling": "Flank milling of a cone frustum: i_f along the tool axis, j_f = k_cone x "
    "k_tool; the depth normal to the flank, and the tilts about j_f and the tool axis.",
    "all": "All six components (the regular compensation).",
    "custom": "The components listed in `relevant`, in the tool frame.",
}
PROCESSES = (*PROCESS_RELEVANCE, "custom")


@dataclass(frozen=True)
class Process:
    """A resolved process: relevant component indices and how to build its feature frame.

    `cone_axis` (3,) is the cone's axis in workpiece coordinates (flank milling only).
    """

    name: str
    relevant: tuple[int, ...]
    cone_axis: tuple[float, float, float] | None = None
    feed_frame: bool = False

    @property
    def relevant_names(self) -> tuple[str, ...]:
        return tuple(COMPONENTS[i] for i in self.relevant)

    def mask(self) -> Array:
        """(6,) 1.0 on relevant rows: F^T F as a diagonal."""
        out = np.zeros(6)
        out[list(self.relevant)] = 1.0
        return out

    def filtration(self) -> Array:
        """F, (len(relevant), 6)."""
        return np.eye(6)[list(self.relevant)]


def make_process(
    name: str,
    *,
    relevant: Sequence[str] | None = None,
    cone_axis: Sequence[float] | None = None,
    feed_frame: bool = False,
) -> Process:
    """Validate a process specification; raises ProcessError naming the problem."""
    key = str(name).strip().lower()
    if key not in PROCESSES:
        raise ProcessError(f"unknown process {name!r}; valid: {', '.join(PROCESSES)}")
    if key == "custom":
        if not relevant:
            raise ProcessError("process 'custom' needs 'relevant', e.g. ['EZV', 'EAV', 'EBV']")
        idx = []
        for comp in relevant:
            c = str(comp).strip().upper()
            if not c.startswith("E"):
                c = "E" + c
            if c not in COMPONENTS:
                raise ProcessError(
                    f"unknown component {comp!r} in 'relevant'; valid: {', '.join(COMPONENTS)}"
                )
            idx.append(COMPONENTS.index(c))
        rel = tuple(sorted(set(idx)))
    else:
        if relevant:
            raise ProcessError(f"'relevant' is only for process 'custom', not {key!r}")
        rel = tuple(COMPONENTS.index(c) for c in PROCESS_RELEVANCE[key])
    axis: tuple[float, float, float] | None = None
    if key == "flank_milling":
        if cone_axis is None:
            raise ProcessError("process 'flank_milling' needs 'cone_axis' (workpiece coordinates)")
        v = np.asarray(cone_axis, dtype=float)
        if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) < 1e-12:
            raise ProcessError(f"cone_axis must be a non-zero vector of 3 numbers, got {cone_axis}")
        v = v / np.linalg.norm(v)
        axis = (float(v[0]), float(v[1]), float(v[2]))
    elif cone_axis is not None:
        raise ProcessError(f"'cone_axis' is only for process 'flank_milling', not {key!r}")
    if feed_frame and key != "slot_milling":
        raise ProcessError("'feed_frame' is only for process 'slot_milling'")
    return Process(key, rel, axis, bool(feed_frame))


def feature_frames(
    process: Process, workpiece2tool_rotation: Array, tip_positions: Array | None = None
) -> Array:
    """Feature-frame rotations R (N, 3, 3) in the DCL frame (rows i_f, j_f, k_f).

    `workpiece2tool_rotation` (N, 3, 3): rotation part of the nominal T_wt (tool axes in workpiece
    coordinates as columns); `tip_positions` (N, 3) mm in workpiece coordinates, for the feed frame.
    """
    n_pts = workpiece2tool_rotation.shape[0]
    eye = np.broadcast_to(np.eye(3), (n_pts, 3, 3)).copy()
    if process.name == "flank_milling" and process.cone_axis is not None:
        k_cone = np.einsum("nji,j->ni", workpiece2tool_rotation, np.asarray(process.cone_axis))
        i_f = np.broadcast_to(np.array([0.0, 0.0, 1.0]), (n_pts, 3))
        j_f = np.cross(k_cone, i_f)
        norm = np.linalg.norm(j_f, axis=1)
        # cone axis parallel to the tool axis: the flank normal is undefined; keep the tool x axis
        fallback = norm < 1e-9
        j_f = np.where(fallback[:, None], np.array([0.0, 1.0, 0.0]), j_f / np.where(
            fallback, 1.0, norm)[:, None])
        k_f = np.cross(i_f, j_f)
        return np.stack([i_f, j_f, k_f], axis=1)
    if process.feed_frame and tip_positions is not None and n_pts > 1:
        feed_w = np.gradient(tip_positions, axis=0)
        feed = np.einsum("nji,nj->ni", workpiece2tool_rotation, feed_w)
        feed[:, 2] = 0.0  # project onto the plane normal to the tool axis
        norm = np.linalg.norm(feed, axis=1)
        ok = norm > 1e-9
        i_f = np.where(ok[:, None], feed / np.where(ok, norm, 1.0)[:, None], np.array([1.0, 0, 0]))
        k_f = np.broadcast_to(np.array([0.0, 0.0, 1.0]), (n_pts, 3))
        j_f = np.cross(k_f, i_f)
        return np.stack([i_f, j_f, k_f], axis=1)
    return eye


def to_feature_frame(R: Array, twist: Array) -> Array:
    """H t for twists (N, 6) or Jacobians (N, 6, n): both halves rotated by R (N, 3, 3)."""
    # each half is written into the result (no two half-size arrays and a concatenated copy)
    out = np.empty(np.broadcast_shapes(R.shape[:1], twist.shape[:1]) + twist.shape[1:],
                   dtype=np.result_type(R, twist))
    # einsum, not matmul: matmul into these strided halves allocates a full-size temporary
    # (+120 MB at 10^6 points for a Jacobian)
    spec = "nij,nj->ni" if twist.ndim == 2 else "nij,njk->nik"
    np.einsum(spec, R, twist[:, :3], out=out[:, :3])
    np.einsum(spec, R, twist[:, 3:], out=out[:, 3:])
    return out
