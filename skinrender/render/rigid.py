"""A mesh that moves rigidly from frame to frame (a turning, nodding head), the lights and camera fixed.

:class:`RigidMotion` holds one 4 x 4 matrix per frame, ``x_world = M x_loaded`` (metres, row-major, acting on
column vectors), applied to the vertices of one shape *as loaded* (not to the previous frame's), so no error
accumulates.  A rigid transform keeps lengths, so the loaded unit normals are turned by the same rotation
``R = M[:3, :3]`` (the inverse transpose of a rotation is itself).  :class:`PoseSetter` writes the moved vertex
positions and normals into the scene's parameters; ``params.update()`` then rebuilds the acceleration structure.
The matrices come from the avatar layer (:mod:`skinrender.avatar.motion`: presets, CSV trajectories).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from skinrender.errors import SkinrenderError

__all__ = ["RigidMotion", "PoseSetter"]


@dataclass(frozen=True)
class RigidMotion:
    """Per-frame rigid transforms of the shape ``shape`` (its scene id).

    ``matrices``: (N, 4, 4); ``poses``: per frame the numbers the EXR header and the sidecar record (e.g. yaw,
    pitch, roll in degrees, translation in metres); ``description``: how the trajectory was made (JSON-able).
    """

    shape: str
    matrices: np.ndarray
    poses: list = field(default_factory=list)
    description: dict = field(default_factory=dict)

    def __post_init__(self):
        m = np.asarray(self.matrices, np.float64)
        if m.ndim != 3 or m.shape[1:] != (4, 4) or not np.all(np.isfinite(m)):
            raise SkinrenderError(f"a motion needs finite (N, 4, 4) matrices, got shape {m.shape}")
        r = m[:, :3, :3]
        if np.abs(r @ np.swapaxes(r, 1, 2) - np.eye(3)).max() > 1e-6 or np.any(np.linalg.det(r) < 0):
            raise SkinrenderError("a motion's matrices must be rigid (a rotation and a translation)")
        if self.poses and len(self.poses) != len(m):
            raise SkinrenderError(f"a motion has {len(m)} matrices but {len(self.poses)} poses")
        object.__setattr__(self, "matrices", m)

    def __len__(self) -> int:
        return len(self.matrices)

    @property
    def still(self) -> bool:
        """Whether every frame's matrix is the identity (the fast path can be used)."""
        return bool(np.abs(self.matrices - np.eye(4)).max() == 0.0)

    def record(self) -> dict:
        """What the sidecar's parameters hold (hashed into the sequence id)."""
        return {"shape": self.shape, **self.description, "poses": list(self.poses)}


class PoseSetter:
    """Moves the shape ``motion.shape`` of a traversed scene to frame ``n``'s pose (module docstring)."""

    def __init__(self, mi, params, motion: RigidMotion):
        self.mi, self.params, self.motion = mi, params, motion
        self.key_p, self.key_n = f"{motion.shape}.vertex_positions", f"{motion.shape}.vertex_normals"
        if self.key_p not in params:
            raise SkinrenderError(f"the scene has no mesh '{motion.shape}' to move (no parameter {self.key_p})")
        self.p0 = np.array(params[self.key_p], np.float64).reshape(-1, 3)
        self.n0 = np.array(params[self.key_n], np.float64).reshape(-1, 3) if self.key_n in params else None
        self.current = None

    def set(self, n: int) -> None:
        """Put the shape at frame ``n``'s pose (nothing to do when it is there already)."""
        if self.current == n:
            return
        m = self.motion.matrices[n]
        r, t = m[:3, :3], m[:3, 3]
        self.params[self.key_p] = self.mi.Float(np.ascontiguousarray(self.p0 @ r.T + t, np.float32).ravel())
        if self.n0 is not None:
            self.params[self.key_n] = self.mi.Float(np.ascontiguousarray(self.n0 @ r.T, np.float32).ravel())
        self.params.update()
        self.current = n
