"""Render a scene file with the command line's parameters: the library behind ``skinrender render``.

``render_scene_file`` validates the numbers, turns ``--spp``, ``--resolution``, ``--amplitude`` and ``--param`` into
the scene's declared ``<default>`` parameters, builds the pulse and hands over to
:func:`skinrender.render.sequence.render_sequence`. ``render_chart_demo`` is the chart part of ``skinrender demo``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from skinrender.checks import positive_float, positive_int
from skinrender.errors import SkinrenderError
from skinrender.physio.blood import check_amplitude

__all__ = ["render_scene_file", "render_chart_demo", "DEMO_DEFAULTS"]

#: Small chart sequence for ``skinrender demo``: 1 s at 30 fps, 64x48, 16 spp.
DEMO_DEFAULTS = {"frames": 30, "fps": 30.0, "heart_rate_bpm": 72.0, "resolution": (64, 48), "spp": 16}


def _overrides(scene: Path, spp, resolution, amplitude, params: list[str]) -> dict[str, Any]:
    from skinrender.render.scene import chart_overrides, parse_resolution, scene_defaults

    if not scene.is_file():
        raise SkinrenderError(f"scene file '{scene}' not found; give the path of a Mitsuba 3 scene XML")
    declared = scene_defaults(scene)
    out: dict[str, Any] = {k: v for k, v in chart_overrides().items() if k in declared}

    def put(name, value, flag):
        if name not in declared:
            raise SkinrenderError(f"{flag} needs the scene to declare <default name=\"{name}\" .../>; '{scene}' does not")
        out[name] = value

    if spp is not None:
        put("spp", positive_int("--spp", spp), "--spp")
    if resolution is not None:
        w, h = resolution if isinstance(resolution, tuple) else parse_resolution(resolution)
        put("res_w", w, "--resolution")
        put("res_h", h, "--resolution")
    if amplitude is not None:
        put("amplitude", check_amplitude(amplitude, "--amplitude"), "--amplitude")
    for item in params:
        if "=" not in item:
            raise SkinrenderError(f"--param expects NAME=VALUE, got '{item}'")
        k, v = item.split("=", 1)
        put(k.strip(), v.strip(), "--param")
    return out


def _scene_spp(scene: Path, overrides: dict) -> int:
    from skinrender.render.scene import scene_defaults

    v = overrides.get("spp", scene_defaults(scene).get("spp"))
    if v is None:
        raise SkinrenderError(f"'{scene}' declares no $spp; pass --spp N")
    return positive_int("spp", v)


def render_scene_file(scene: Path, out_dir: Path, *, frames, fps, bpm, waveform, spp, resolution, amplitude, seed, mode,
            variant, params, overwrite, progress) -> dict:
    from skinrender.physio.pulse import make_pulse

    frames = positive_int("--frames", frames)
    fps = positive_float("--fps", fps)
    bpm = positive_float("--bpm", bpm)
    overrides = _overrides(scene, spp, resolution, amplitude, params)
    n_spp = _scene_spp(scene, overrides)
    t_s = np.arange(frames, dtype=np.float64) / fps
    kw = {"seed": seed} if str(waveform).lower() in ("data", "sine") else {}
    pulse = make_pulse(waveform, t_s, bpm, **kw)
    from skinrender.render.sequence import render_sequence

    return render_sequence(
        scene, out_dir, pulse, spp=n_spp, seed=seed, mode=mode, variant=variant, scene_overrides=overrides,
        overwrite=overwrite, progress=progress, extra_parameters={"fps": fps, "waveform": str(waveform)})


def render_chart_demo(out_dir, frames: int = DEMO_DEFAULTS["frames"], *, fps: float = DEMO_DEFAULTS["fps"],
                      heart_rate_bpm: float = DEMO_DEFAULTS["heart_rate_bpm"],
                      resolution: tuple[int, int] = DEMO_DEFAULTS["resolution"], spp: int = DEMO_DEFAULTS["spp"],
                      seed: int = 0, mode: str = "fast", variant: str | None = None, overwrite: bool = False,
                      progress: bool = True) -> dict:
    """Render a short ``scenes/skin_chart.xml`` sequence into ``out_dir``; return its sidecar dict."""
    from skinrender.render.scene import CHART_SCENE, scenes_dir

    return render_scene_file(scenes_dir() / CHART_SCENE, Path(out_dir), frames=frames, fps=fps, bpm=heart_rate_bpm,
                   waveform="data", spp=spp, resolution=tuple(resolution), amplitude=None, seed=seed, mode=mode,
                   variant=variant, params=[], overwrite=overwrite, progress=progress)
