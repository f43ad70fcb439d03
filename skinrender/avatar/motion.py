"""Head motion for ``render-avatar --motion``: presets and CSV trajectories, as per-frame rigid poses.

Convention (the avatar's frame: metres, +Y up, the face looking along +Z, :mod:`skinrender.avatar.render`):

* **yaw** turns the head about +Y (positive: the face turns towards +X, the right of the front camera's image),
  **pitch** about +X (positive: the chin goes down, a nod), **roll** about +Z (positive: the top of the head
  tilts towards -X), all in degrees;  the rotation is ``R = Ry(yaw) Rx(pitch) Rz(roll)`` (intrinsic yaw, then pitch,
  then roll: the Tait-Bryan order of head-pose data such as SCAMPS's and of the biomechanics convention
  for the head, Wu et al. 2002, ISB recommendation, J. Biomech. 35:543);
* the rotation is about the **pivot**, the centre of the mesh's bounding box (near the middle of a scanned head,
  between the ears), then the head is **translated** by ``(tx_m, ty_m, tz_m)`` metres;
* the camera and the lights stay where they are: only the mesh moves.

Presets (:data:`MOTION_PRESETS`): every one is smooth and slow, its frequencies below 0.5 Hz, under the lowest heart
rate skinrender makes (40 BPM = 0.67 Hz), so motion and pulse stay apart in frequency; amplitudes are those of
a seated person who is not asked to keep still (the SCAMPS avatars turn and nod by up to about 20 degrees:
McDuff et al. 2022, "SCAMPS: Synthetics for Camera Measurement of Physiological Signals", NeurIPS Datasets track).

A CSV trajectory has a header row naming some of ``frame, t_s, yaw_deg, pitch_deg, roll_deg, tx_m, ty_m, tz_m``
(missing pose columns are 0) and one row per frame: as many rows as frames, in order.
"""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path

import numpy as np

from skinrender.errors import SkinrenderError

__all__ = ["MOTION_PRESETS", "POSE_COLUMNS", "pose_table", "pose_matrices", "head_motion", "motion_label",
           "is_moving"]

#: The pose numbers of one frame (degrees and metres, module docstring).
POSE_COLUMNS = ("yaw_deg", "pitch_deg", "roll_deg", "tx_m", "ty_m", "tz_m")
#: Presets: column -> (amplitude, frequency in Hz, phase in radians) of a sine, summed per column.
MOTION_PRESETS = {
    "still": {},
    # a slow look left and right: +-15 degrees over a 10 s period
    "turn": {"yaw_deg": [(15.0, 0.1, 0.0)]},
    # a nod: +-8 degrees at one nod per 4 s
    "nod": {"pitch_deg": [(8.0, 0.25, 0.0)]},
    # a small sway: the head tilts +-3 degrees and drifts +-1 cm sideways and +-0.5 cm in depth
    "sway": {"roll_deg": [(3.0, 0.15, 0.0)], "tx_m": [(0.01, 0.12, 0.5)], "tz_m": [(0.005, 0.08, 1.3)]},
}
#: Largest rotation (degrees) and translation (metres) a trajectory may ask for.
MAX_ANGLE_DEG = 90.0
MAX_SHIFT_M = 1.0


def _preset_table(name: str, t_s: np.ndarray) -> dict[str, np.ndarray]:
    table = {c: np.zeros_like(t_s) for c in POSE_COLUMNS}
    for col, terms in MOTION_PRESETS[name].items():
        for amp, f_hz, phase in terms:
            table[col] = table[col] + amp * np.sin(2 * math.pi * f_hz * t_s + phase)
    return table


def _csv_table(path: Path, n_frames: int) -> dict[str, np.ndarray]:
    try:
        with path.open(newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise SkinrenderError(f"cannot read the motion CSV '{path}': {exc}") from exc
    if not rows:
        raise SkinrenderError(f"the motion CSV '{path}' has no rows; give a header and one row per frame")
    unknown = set(rows[0]) - set(POSE_COLUMNS) - {"frame", "t_s"}
    if unknown:
        raise SkinrenderError(f"the motion CSV '{path}' has unknown column(s) {sorted(unknown)}; use "
                              f"{', '.join(POSE_COLUMNS)} (and optionally frame, t_s)")
    if len(rows) != n_frames:
        raise SkinrenderError(f"the motion CSV '{path}' has {len(rows)} rows for {n_frames} frames; give one row "
                              "per frame")
    table = {}
    for col in POSE_COLUMNS:
        try:
            table[col] = np.array([float(r.get(col) or 0.0) for r in rows], np.float64)
        except ValueError as exc:
            raise SkinrenderError(f"the motion CSV '{path}' column {col}: {exc}") from exc
    return table


def pose_table(spec, t_s) -> dict[str, np.ndarray]:
    """Per-frame poses ``{column: (N,)}`` of a preset name or a CSV path at the frame times ``t_s`` (s)."""
    t_s = np.asarray(t_s, np.float64).ravel()
    if str(spec) in MOTION_PRESETS:
        table = _preset_table(str(spec), t_s)
    elif isinstance(spec, (str, os.PathLike)) and Path(spec).is_file():
        table = _csv_table(Path(spec), t_s.size)
    else:
        raise SkinrenderError(f"motion '{spec}' is neither a preset ({', '.join(MOTION_PRESETS)}) nor a CSV file")
    for col, v in table.items():
        lim = MAX_ANGLE_DEG if col.endswith("_deg") else MAX_SHIFT_M
        if not np.all(np.isfinite(v)) or np.abs(v).max(initial=0.0) > lim:
            raise SkinrenderError(f"motion '{spec}': {col} must be finite and within +-{lim:g} "
                                  f"({'degrees' if col.endswith('_deg') else 'metres'})")
    return table


def _rotation(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """``Ry(yaw) Rx(pitch) Rz(roll)`` (degrees, module docstring).

    >>> np.round(_rotation(90, 0, 0) @ [0, 0, 1], 6).tolist()   # the face (+Z) turns to +X
    [1.0, 0.0, 0.0]
    >>> np.round(_rotation(0, 90, 0) @ [0, 0, 1], 6).tolist()   # pitch +90: the face looks down (-Y)
    [0.0, -1.0, 0.0]
    """
    y, p, r = (math.radians(a) for a in (yaw, pitch, roll))
    ry = np.array([[math.cos(y), 0, math.sin(y)], [0, 1, 0], [-math.sin(y), 0, math.cos(y)]])
    rx = np.array([[1, 0, 0], [0, math.cos(p), -math.sin(p)], [0, math.sin(p), math.cos(p)]])
    rz = np.array([[math.cos(r), -math.sin(r), 0], [math.sin(r), math.cos(r), 0], [0, 0, 1]])
    return ry @ rx @ rz


def pose_matrices(table: dict[str, np.ndarray], pivot_m) -> np.ndarray:
    """(N, 4, 4) matrices ``x -> R (x - pivot) + pivot + t`` of a pose table (module docstring)."""
    c = np.asarray(pivot_m, np.float64)
    n = len(table["yaw_deg"])
    out = np.tile(np.eye(4), (n, 1, 1))
    for i in range(n):
        r = _rotation(table["yaw_deg"][i], table["pitch_deg"][i], table["roll_deg"][i])
        t = np.array([table["tx_m"][i], table["ty_m"][i], table["tz_m"][i]])
        out[i, :3, :3] = r
        out[i, :3, 3] = c - r @ c + t
    return out


def is_moving(spec) -> bool:
    """Whether a preset or CSV moves the head (a CSV always counts as moving; ``still`` does not)."""
    return str(spec) not in MOTION_PRESETS or bool(MOTION_PRESETS[str(spec)])


def motion_label(spec) -> str:
    """How the sidecar names a motion: the preset, or the CSV file's name."""
    return str(spec) if str(spec) in MOTION_PRESETS else f"csv:{Path(spec).name}"


def head_motion(spec, t_s, mesh, shape: str = "head"):
    """The :class:`skinrender.render.rigid.RigidMotion` of ``spec`` (preset or CSV) for the loaded ``mesh``
    (:class:`skinrender.avatar.mesh.MeshData`, metres) at the frame times ``t_s``."""
    from skinrender.render.rigid import RigidMotion

    table = pose_table(spec, t_s)
    pos = np.asarray(mesh.positions_m, np.float64)
    pivot = 0.5 * (pos.min(axis=0) + pos.max(axis=0))
    poses = [{c: float(table[c][i]) for c in POSE_COLUMNS} for i in range(len(table["yaw_deg"]))]
    desc = {"motion": motion_label(spec), "pivot_m": [float(x) for x in pivot],
            "convention": "R = Ry(yaw) Rx(pitch) Rz(roll) about pivot_m, then + (tx, ty, tz); degrees, metres, "
                          "+Y up, face along +Z; camera and lights fixed"}
    return RigidMotion(shape, pose_matrices(table, pivot), poses, desc)
