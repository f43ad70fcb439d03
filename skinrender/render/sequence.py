"""Render a pulsing scene to a resumable sequence of multichannel EXR frames.

A pulse ``p(t)`` (unitless blood-volume pulse, systole positive) drives one or
more scalar scene parameters, each ``theta_k(t) = base_k + slope_k * p(t)``
(a bare key means ``theta_k = p``, e.g. a skin BSDF's ``<id>.pulse``).

Two modes, both with **correlated sampling** (every render uses the same
``seed``, Russian roulette is disabled by ``rr_depth = max_depth + 1``, so no
sampling decision depends on the pulse and frame-to-frame Monte Carlo noise
cancels):

``exact``
    every frame is rendered: ``I_n = render(theta(p_n), seed)``.
``fast``
    one primal and one same-seed forward-mode derivative per anchor ``a``
    (default: the single anchor ``a = 0``), then each frame is synthesised
    from the nearest anchor as::

        I(p) = I_a * exp((p - a) * G_a / I_a),      G_a = dI/dp at p = a

    (Beer-Lambert form: blood absorption scales reflected light
    exponentially in the absorber change; to first order identical to
    ``I_a + (p - a) G_a``).  Where ``I_a <= 1e-12`` (background) the linear
    form ``I_a + (p - a) G_a`` is used.

Time-varying parameter values are set with ``dr.make_opaque`` so the
rendering kernel is compiled once and replayed for every frame (checked by
``tests/test_sequence.py`` with ``dr.kernel_history``).

Output, in ``out_dir``:

* ``frame_00000.exr`` ... : channels ``R, G, B`` (the spectral render
  developed by Mitsuba's film to linear sRGB) plus the requested AOVs
  (``uv.U``, ``uv.V``, ``skin_mask``, ``perfusion``, ``blood``), header
  attributes ``frame_index``, ``t_s``, ``pulse``, ``heart_rate_bpm``,
  ``sequence_id`` (hash of the parameter set), ``mode``, ``spp``, ``seed``;
* ``sequence.json`` : all parameters, versions, and per-frame ``t_s``/``pulse``
  with a ``complete`` flag, rewritten atomically after every frame (in fast
  mode at most once a second, and always at the end or on an interruption).

AOVs are point-sampled once at pixel centres (primary rays, no filtering):
``uv`` and ``perfusion`` do not change over time; ``blood`` is linear in the
pulse for the skin BSDF (``blood = blood_0 (1 + amplitude * perfusion * p)``),
so it is evaluated at ``p = 0`` and ``p = 1`` and per frame
``blood(p) = blood(0) + p * (blood(1) - blood(0))``.

A run interrupted by Ctrl-C or a crash restarts where it stopped: frames that
are complete and carry the same ``sequence_id`` are kept, leftovers of
half-written files are removed, and a folder holding a different parameter
set is refused (use a new folder or ``overwrite=True``).
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from skinrender.io.atomic import json_default, write_json_atomic
from skinrender.errors import SkinrenderError
from skinrender.io.exr import read_exr, write_exr

__all__ = [
    "PulseDrive", "render_sequence", "synthesize_frame", "AOV_NAMES", "SIDECAR", "frame_name",
    "find_pulse_keys", "SEQUENCE_FORMAT", "pulse_drives", "set_pulse", "sequence_integrator", "render_aovs",
]

#: AOVs :func:`render_sequence` can add to each frame.
AOV_NAMES = ("uv", "skin_mask", "perfusion", "blood")
SIDECAR = "sequence.json"
SEQUENCE_FORMAT = "skinrender.sequence/1"
#: In fast mode (frames cost milliseconds) the sidecar is rewritten at most this often, and always
#: at the end or on an interruption; frames on disk but not yet recorded are recognised on resume
#: by their header (frame_index, sequence_id).
SIDECAR_INTERVAL_S = 1.0
#: Radiance below which the fast path switches from the exponential to the linear form.
I0_FLOOR = 1e-12


def frame_name(index: int) -> str:
    """``frame_00000.exr`` style file name.

    >>> frame_name(42)
    'frame_00042.exr'
    """
    return f"frame_{index:05d}.exr"


@dataclass(frozen=True)
class PulseDrive:
    """A scene parameter driven by the pulse: ``value = base + slope * p``."""

    key: str
    base: float = 0.0
    slope: float = 1.0

    def value(self, p: float) -> float:
        return self.base + self.slope * p


def pulse_drives(keys: Iterable) -> list[PulseDrive]:
    """:class:`PulseDrive` objects for parameter keys (a key string drives its parameter as ``0 + 1 * p``)."""
    out = []
    for k in keys:
        if isinstance(k, PulseDrive):
            out.append(k)
        elif isinstance(k, str):
            out.append(PulseDrive(k))
        elif isinstance(k, (tuple, list)) and len(k) == 3:
            out.append(PulseDrive(str(k[0]), float(k[1]), float(k[2])))
        else:
            raise SkinrenderError(f"cannot drive {k!r}: give a parameter key, (key, base, slope) or PulseDrive")
    if not out:
        raise SkinrenderError("no scene parameter to drive with the pulse: pass keys=[...] (e.g. 'skin.pulse')")
    return out


def find_pulse_keys(params) -> list[str]:
    """The traversed parameter keys that end in ``.pulse`` (skin BSDFs)."""
    return sorted(k for k in params.keys() if k == "pulse" or k.endswith(".pulse"))


def synthesize_frame(I_a: np.ndarray, G_a: np.ndarray, dp: float) -> np.ndarray:
    """``I_a * exp(dp * G_a / I_a)``, linear ``I_a + dp * G_a`` where ``I_a <= I0_FLOOR``.

    >>> float(synthesize_frame(np.array([2.0]), np.array([-0.2]), 1.0)[0])  # 2 exp(-0.1)
    1.809674836071919
    >>> float(synthesize_frame(np.array([0.0]), np.array([0.5]), 2.0)[0])
    1.0
    """
    I_a = np.asarray(I_a, np.float64)
    G_a = np.asarray(G_a, np.float64)
    ok = I_a > I0_FLOOR
    ratio = np.divide(G_a, I_a, out=np.zeros_like(I_a), where=ok)
    return np.where(ok, I_a * np.exp(dp * ratio), I_a + dp * G_a)


# --------------------------------------------------------------------------- pulse helpers

def _pulse_arrays(pulse) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    try:
        t_s = np.asarray(pulse.t_s, np.float64).ravel()
        value = np.asarray(pulse.value, np.float64).ravel()
    except AttributeError as exc:
        raise SkinrenderError("the pulse must have t_s and value arrays (skinrender.physio.pulse.make_pulse)") from exc
    if t_s.size == 0:
        raise SkinrenderError("the pulse has no samples: ask for at least one frame (--frames N with N >= 1)")
    if t_s.shape != value.shape:
        raise SkinrenderError(f"pulse t_s ({t_s.size}) and value ({value.size}) differ in length")
    if not (np.all(np.isfinite(t_s)) and np.all(np.isfinite(value))):
        raise SkinrenderError("the pulse contains NaN or infinite values")
    hr = np.asarray(getattr(pulse, "heart_rate_bpm", np.nan), np.float64).ravel()
    if hr.size == 1:
        hr = np.full(t_s.shape, float(hr[0]))
    elif hr.size != t_s.size:
        hr = np.full(t_s.shape, float(np.mean(hr)))
    return t_s, value, hr


def _pulse_record(pulse) -> dict:
    if hasattr(pulse, "to_dict"):
        d = pulse.to_dict()
    else:
        d = {"kind": getattr(pulse, "kind", type(pulse).__name__)}
    return json.loads(json.dumps(d, default=json_default))


# --------------------------------------------------------------------------- mitsuba helpers

def _set_opaque(mi, dr, params, key: str, value: float) -> None:
    current = params[key]
    new = type(current)(value) if not isinstance(current, (int, float)) else mi.Float(value)
    dr.make_opaque(new)
    params[key] = new


def set_pulse(mi, dr, params, drives: Sequence[PulseDrive], p: float) -> None:
    """Set every driven scene parameter for pulse value ``p`` and update the scene once."""
    for d in drives:
        _set_opaque(mi, dr, params, d.key, d.value(p))
    params.update()


def sequence_integrator(scene):
    """``prb_fwd`` with the scene integrator's ``max_depth`` and Russian roulette disabled."""
    from skinrender.render.integrator import make_integrator

    max_depth = int(getattr(scene.integrator(), "max_depth", 8))
    if max_depth > 64:  # -1 (infinite) maps to 2**32 - 1
        raise SkinrenderError("the scene integrator has max_depth=-1 (unbounded); set a finite max_depth (e.g. 8)")
    return make_integrator(max_depth=max_depth, rr_depth=max_depth + 1), max_depth


def _film_size(scene) -> tuple[int, int]:
    film = scene.sensors()[0].film()
    w, h = (int(v) for v in film.crop_size())
    return w, h


def _pixel_centre_hits(mi, dr, scene):
    """Primary-ray surface interactions through every pixel centre (row-major)."""
    sensor = scene.sensors()[0]
    film = sensor.film()
    full = mi.ScalarVector2f(film.size())
    offset = mi.ScalarVector2f(film.crop_offset())
    w, h = _film_size(scene)
    idx = dr.arange(mi.UInt32, w * h)
    pos = mi.Vector2f(mi.Float(idx % w) + 0.5, mi.Float(idx // w) + 0.5)
    ray, _ = sensor.sample_ray(0.0, 0.5, (pos + offset) / full, mi.Point2f(0.5, 0.5))
    si = scene.ray_intersect(ray)
    return si, w, h


def _driven_bsdfs(params, drives) -> set[str]:
    """Parameter-key prefixes (object ids) of the BSDFs the pulse drives."""
    return {d.key.rsplit(".", 1)[0] for d in drives if "." in d.key}


def _eval_attr(bsdf, name: str, si, active):
    fn = getattr(bsdf, "eval_attribute_1", None)
    has = getattr(bsdf, "has_attribute", None)
    if fn is None or has is None or not has(name):
        return None
    return fn(name, si, active)


def render_aovs(mi, dr, scene, params, drives, aovs: Sequence[str]) -> tuple[dict, dict]:
    """Static AOV channels and the linear blood model ``(blood0, dblood_dp)``."""
    si, w, h = _pixel_centre_hits(mi, dr, scene)
    valid = si.is_valid()
    shape = lambda a: np.array(a, np.float32).reshape(h, w)  # noqa: E731
    out: dict[str, np.ndarray] = {}
    if "uv" in aovs:
        out["uv.U"] = shape(dr.select(valid, si.uv.x, 0.0))
        out["uv.V"] = shape(dr.select(valid, si.uv.y, 0.0))
    want = [a for a in ("skin_mask", "perfusion", "blood") if a in aovs]
    blood_lin = {}
    if not want:
        return out, blood_lin
    driven = _driven_bsdfs(params, drives)
    mask = dr.zeros(mi.Float, w * h)
    perf = dr.zeros(mi.Float, w * h)
    blood = {0.0: dr.zeros(mi.Float, w * h), 1.0: dr.zeros(mi.Float, w * h)}
    for p in (0.0, 1.0):
        set_pulse(mi, dr, params, drives, p)
        for s in scene.shapes():
            bsdf = s.bsdf()
            if bsdf is None:
                continue
            sel = valid & (si.shape == mi.ShapePtr(s))
            is_skin = bsdf.id() in driven or any(k.startswith(f"{s.id()}.bsdf") for k in driven)
            if p == 0.0 and is_skin:
                mask = dr.select(sel, 1.0, mask)
            if p == 0.0 and "perfusion" in want:
                v = _eval_attr(bsdf, "perfusion", si, sel)
                if v is not None:
                    perf = dr.select(sel, v, perf)
            if "blood" in want:
                v = _eval_attr(bsdf, "blood", si, sel)
                if v is not None:
                    blood[p] = dr.select(sel, v, blood[p])
    if "skin_mask" in want:
        out["skin_mask"] = shape(mask)
    if "perfusion" in want:
        out["perfusion"] = shape(perf)
    if "blood" in want:
        b0 = shape(blood[0.0])
        blood_lin = {"blood0": b0, "dblood_dp": shape(blood[1.0]) - b0}
    return out, blood_lin


# --------------------------------------------------------------------------- sidecar / resume

def _hash(parameters: Mapping) -> str:
    text = json.dumps(parameters, sort_keys=True, default=json_default)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _versions(mi, dr) -> dict:
    import skinrender

    return {"skinrender": skinrender.__version__, "mitsuba": mi.__version__, "drjit": dr.__version__}


def _clean_partials(out_dir: Path) -> None:
    """Remove leftovers of half-written files (``.frame_*.part-*``) from a crashed run."""
    for p in out_dir.glob(".frame_*.part-*"):
        p.unlink(missing_ok=True)
    for p in out_dir.glob(f".{Path(SIDECAR).stem}.part-*"):
        p.unlink(missing_ok=True)


def _clear_outputs(out_dir: Path) -> None:
    for p in list(out_dir.glob("frame_*.exr")) + [out_dir / SIDECAR]:
        p.unlink(missing_ok=True)
    _clean_partials(out_dir)


def _diff(old: Mapping, new: Mapping) -> list[str]:
    keys = sorted(set(old) | set(new))
    return [k for k in keys if json.dumps(old.get(k), sort_keys=True, default=json_default)
            != json.dumps(new.get(k), sort_keys=True, default=json_default)]


def _frame_ok(path: Path, index: int, sequence_id: str) -> bool:
    if not path.is_file():
        return False
    try:
        _, attrs = read_exr(path)
    except SkinrenderError:
        return False
    return attrs.get("sequence_id") == sequence_id and attrs.get("frame_index") == index


def _prepare_dir(out_dir: Path, parameters: dict, sequence_id: str, resume: bool, overwrite: bool) -> set[int]:
    """Create/validate ``out_dir``; return the indices of frames already complete."""
    if out_dir.exists() and not out_dir.is_dir():
        raise SkinrenderError(f"output '{out_dir}' is a file; give a folder for the frames")
    if not out_dir.exists():
        if not out_dir.parent.exists():
            raise SkinrenderError(f"the folder '{out_dir.parent}' for output '{out_dir}' does not exist; create it first")
        out_dir.mkdir()
        return set()
    if overwrite:
        _clear_outputs(out_dir)
        return set()
    sidecar = out_dir / SIDECAR
    frames_present = sorted(out_dir.glob("frame_*.exr"))
    if not sidecar.exists():
        if frames_present:
            raise SkinrenderError(
                f"'{out_dir}' holds frames but no {SIDECAR}; use a new folder or pass --overwrite to replace them")
        _clean_partials(out_dir)
        return set()
    if not resume:
        raise SkinrenderError(f"'{out_dir}' already holds a sequence; use a new folder, resume it, or pass --overwrite")
    try:
        old = json.loads(sidecar.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise SkinrenderError(f"{sidecar} is unreadable ({exc}); use a new folder or pass --overwrite") from exc
    if old.get("sequence_id") != sequence_id:
        changed = _diff(old.get("parameters", {}), parameters)
        raise SkinrenderError(
            f"'{out_dir}' holds a sequence rendered with different parameters ({', '.join(changed) or 'format'}); "
            "use a new folder or pass --overwrite to replace it")
    _clean_partials(out_dir)
    done = set()
    for fr in old.get("frames", []):
        i = int(fr["index"])
        path = out_dir / frame_name(i)
        if fr.get("complete") and path.is_file():
            done.add(i)
        elif _frame_ok(path, i, sequence_id):  # renamed into place just before a crash, sidecar not yet updated
            done.add(i)
    return done


# --------------------------------------------------------------------------- main entry

def render_sequence(
    scene_or_path,
    out_dir: str | os.PathLike,
    pulse,
    *,
    spp: int,
    seed: int = 0,
    mode: str = "fast",
    keys: Sequence | None = None,
    aovs: Sequence[str] = AOV_NAMES,
    anchors: Sequence[float] = (0.0,),
    progress: bool = True,
    resume: bool = True,
    overwrite: bool = False,
    variant: str | None = None,
    scene_overrides: Mapping[str, Any] | None = None,
    extra_parameters: Mapping[str, Any] | None = None,
    on_frame: Callable[[int], None] | None = None,
) -> dict:
    """Render ``pulse`` through ``scene_or_path`` into ``out_dir``; return the final sidecar dict.

    ``scene_or_path``: a loaded ``mi.Scene`` or a scene XML path (loaded with
    :func:`skinrender.render.scene.load_scene` and ``scene_overrides``).
    ``pulse``: an object with ``t_s``, ``value`` (unitless, systole positive)
    and ``heart_rate_bpm`` (e.g. :func:`skinrender.physio.pulse.make_pulse`).
    ``keys``: parameters to drive (default: every traversed ``*.pulse`` key).
    ``mode``: ``"fast"`` (anchors + forward derivative) or ``"exact"``.
    ``on_frame(index)`` is called after each frame is on disk and recorded.
    """
    from tqdm.auto import tqdm

    from skinrender.render.backend import mitsuba

    if mode not in ("fast", "exact"):
        raise SkinrenderError(f"unknown mode '{mode}'; use 'fast' or 'exact'")
    if int(spp) < 1:
        raise SkinrenderError(f"spp must be >= 1 (got {spp})")
    bad = [a for a in aovs if a not in AOV_NAMES]
    if bad:
        raise SkinrenderError(f"unknown AOV(s) {bad}; choose from {', '.join(AOV_NAMES)}")
    anchors = tuple(float(a) for a in anchors)
    if not anchors:
        raise SkinrenderError("the fast path needs at least one anchor pulse value (default 0)")
    t_s, values, hr = _pulse_arrays(pulse)
    n = t_s.size

    mi = mitsuba(variant)
    import drjit as dr

    if isinstance(scene_or_path, (str, os.PathLike)):
        from skinrender.render.scene import load_scene

        scene_path = Path(scene_or_path)
        scene = load_scene(scene_path, variant=variant, **dict(scene_overrides or {}))
        scene_desc = {"path": str(scene_path), "sha256": hashlib.sha256(scene_path.read_bytes()).hexdigest(),
                      "overrides": {k: str(v) for k, v in (scene_overrides or {}).items()}}
    else:
        scene = scene_or_path
        scene_desc = {"path": None, "description": "in-memory mi.Scene"}
    params = mi.traverse(scene)
    drives = pulse_drives(keys if keys is not None else find_pulse_keys(params))
    missing = [d.key for d in drives if d.key not in params]
    if missing:
        raise SkinrenderError(f"scene parameter(s) {missing} not found; pulse-driven keys available: "
                              f"{find_pulse_keys(params) or 'none'}")
    integrator, max_depth = sequence_integrator(scene)
    w, h = _film_size(scene)

    parameters = {
        "format": SEQUENCE_FORMAT,
        "scene": scene_desc,
        "mode": mode, "spp": int(spp), "seed": int(seed), "resolution": [w, h],
        "variant": mi.variant(),
        "integrator": {"type": "prb_fwd", "max_depth": max_depth, "rr_depth": max_depth + 1},
        "drive": [{"key": d.key, "base": d.base, "slope": d.slope} for d in drives],
        "anchors": list(anchors) if mode == "fast" else None,
        "aovs": list(aovs),
        "pulse": _pulse_record(pulse),
        "t_s": t_s.tolist(), "pulse_value": values.tolist(),
        "heart_rate_bpm": float(np.mean(hr)),
        "extra": json.loads(json.dumps(dict(extra_parameters or {}), default=json_default)),
    }
    sequence_id = _hash(parameters)
    out_dir = Path(out_dir)
    done = _prepare_dir(out_dir, parameters, sequence_id, resume, overwrite)

    sidecar = {
        "format": SEQUENCE_FORMAT,
        "sequence_id": sequence_id,
        "parameters": parameters,
        "versions": _versions(mi, dr),
        "n_frames": n,
        "frames": [{"index": i, "file": frame_name(i), "t_s": float(t_s[i]), "pulse": float(values[i]),
                    "heart_rate_bpm": float(hr[i]), "complete": i in done} for i in range(n)],
        "complete": len(done) == n,
    }
    write_json_atomic(out_dir / SIDECAR, sidecar)
    if len(done) == n:
        return sidecar

    static, blood_lin = render_aovs(mi, dr, scene, params, drives, aovs)

    anchor_imgs: dict[float, tuple[np.ndarray, np.ndarray]] = {}
    if mode == "fast":
        from skinrender.render.integrator import render_pulse_derivative

        for a in anchors:
            anchor_imgs[a] = render_pulse_derivative(
                scene, params, [(d.key, d.base, d.slope) for d in drives], spp=int(spp), seed=int(seed),
                pulse=a, integrator=integrator)
        anchor_arr = np.array(anchors)

    last_write = time.monotonic()
    bar = tqdm(total=n, initial=len(done), disable=not progress, desc=f"render ({mode})", unit="frame")
    try:
        for i in range(n):
            if i in done:
                continue
            p = float(values[i])
            if mode == "exact":
                set_pulse(mi, dr, params, drives, p)
                img = np.array(integrator.render(scene, seed=int(seed), spp=int(spp)), np.float32)
            else:
                a = float(anchor_arr[np.argmin(np.abs(anchor_arr - p))])
                I_a, G_a = anchor_imgs[a]
                img = synthesize_frame(I_a, G_a, p - a).astype(np.float32)
            channels = {"R": img[..., 0], "G": img[..., 1], "B": img[..., 2]}
            channels.update(static)
            if blood_lin:
                channels["blood"] = blood_lin["blood0"] + np.float32(p) * blood_lin["dblood_dp"]
            attrs = {"frame_index": i, "t_s": float(t_s[i]), "pulse": p, "heart_rate_bpm": float(hr[i]),
                     "sequence_id": sequence_id, "mode": mode, "spp": int(spp), "seed": int(seed),
                     "variant": mi.variant(), "colorspace": "linear sRGB (Rec. 709 primaries, D65 white)"}
            write_exr(out_dir / frame_name(i), channels, attrs)
            done.add(i)
            sidecar["frames"][i]["complete"] = True
            sidecar["complete"] = len(done) == n
            now = time.monotonic()
            if mode == "exact" or now - last_write >= SIDECAR_INTERVAL_S or sidecar["complete"]:
                write_json_atomic(out_dir / SIDECAR, sidecar)
                last_write = now
            bar.update(1)
            if on_frame is not None:
                on_frame(i)
    finally:
        bar.close()
        write_json_atomic(out_dir / SIDECAR, sidecar)  # record every finished frame, also on Ctrl-C
    return sidecar
