"""Head motion of avatar clips: where the manifest's ``motion`` axis meets ``render_avatar(motion=...)``.

A value is a preset of :data:`skinrender.avatar.motion.MOTION_PRESETS` (``still``, ``turn``, ``nod``, ``sway``) or a
CSV trajectory relative to the manifest (:mod:`skinrender.avatar.motion`).  A moving head renders every frame, so
such manifests need ``render: {mode: exact}`` (checked by :mod:`skinrender.batch.manifest`).
"""

from __future__ import annotations

from pathlib import Path

from skinrender.errors import SkinrenderError

__all__ = ["check_motion", "motion_kwargs"]


def check_motion(value, where: str, base: Path) -> str:
    """The motion value of a manifest (``where``: its JSON path; ``base``: the manifest's folder for a CSV): the
    preset name, or the CSV's absolute path."""
    from skinrender.avatar.motion import MOTION_PRESETS

    if not isinstance(value, str):
        raise SkinrenderError(f"{where}: motion must be a preset name or a CSV path, got {value!r}")
    if value in MOTION_PRESETS:
        return value
    if value.lower().endswith(".csv"):
        p = (base / value).resolve()
        if not p.is_file():
            raise SkinrenderError(f"{where}: motion file '{value}' does not exist")
        return str(p)
    raise SkinrenderError(f"{where}: unknown motion '{value}'; use one of {', '.join(MOTION_PRESETS)} or a CSV path")


def motion_kwargs(value: str) -> dict:
    """The keyword arguments that hand a checked ``value`` to ``render_avatar``."""
    return {"motion": value}
