"""Load Mitsuba scene files with parameter overrides and clear errors.

``load_scene(path, spp=16, res_w=64, ...)`` is ``mi.load_file`` plus:

* the Mitsuba variant comes from :mod:`skinrender.render.backend` (unknown
  variant or missing/old libLLVM -> :class:`SkinrenderError` saying what to install);
* skinrender's plugins (``prb_fwd`` and, when available, the ``skin`` BSDF)
  are registered first;
* every file the scene references (``<string name="filename" value="...">``:
  meshes, bitmaps) is resolved with the scene's ``<default>`` values and the
  overrides and checked *before* loading, so a missing texture is reported by
  name together with the ``$parameter`` to change;
* a scene Mitsuba refuses is reported with Mitsuba's own message.

Scene parameters in the XML are ``$name`` references with ``<default name=...
value=...>`` tags (Mitsuba 3 scene format, "Default parameter values").
"""

from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

from skinrender.errors import SkinrenderError

__all__ = ["load_scene", "scene_defaults", "referenced_files", "check_referenced_files", "chart_overrides",
           "CHART_SCENE", "HEAD_TEMPLATE", "scenes_dir", "register_plugins", "parse_resolution"]

_VAR = re.compile(r"\$([A-Za-z_][A-Za-z0-9_]*)")


def scenes_dir() -> Path:
    """The repository's ``scenes/`` folder (next to the package)."""
    return Path(__file__).resolve().parents[2] / "scenes"


CHART_SCENE = "skin_chart.xml"
HEAD_TEMPLATE = "head_template.xml"


def _parse(path: Path) -> ET.Element:
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise SkinrenderError(f"scene '{path}' is not valid XML: {exc}") from exc


def scene_defaults(path: str | os.PathLike) -> dict[str, str]:
    """The ``<default name=... value=...>`` parameters of a scene file."""
    root = _parse(Path(path))
    return {el.get("name"): el.get("value") for el in root.iter("default") if el.get("name")}


def _substitute(text: str, values: dict[str, str], path: Path) -> str:
    def repl(m):
        name = m.group(1)
        if name not in values:
            raise SkinrenderError(
                f"scene '{path}' uses ${name} but gives it no default; pass {name}=... "
                f"(e.g. --param {name}=VALUE)")
        return str(values[name])

    return _VAR.sub(repl, text)


def referenced_files(path: str | os.PathLike, **overrides: Any) -> list[tuple[str, Path, list[str]]]:
    """``[(xml value, resolved path, $parameters used)]`` for every ``filename`` in the scene.

    Relative paths are resolved against the scene file's folder, as Mitsuba's
    file resolver does.
    """
    path = Path(path)
    values = {**scene_defaults(path), **{k: str(v) for k, v in overrides.items()}}
    out = []
    for el in _parse(path).iter("string"):
        if el.get("name") != "filename":
            continue
        raw = el.get("value", "")
        resolved = Path(_substitute(raw, values, path)).expanduser()
        if not resolved.is_absolute():
            resolved = path.parent / resolved
        out.append((raw, resolved, _VAR.findall(raw)))
    return out


def check_referenced_files(path: str | os.PathLike, **overrides: Any) -> None:
    """Raise :class:`SkinrenderError` naming every referenced file that does not exist."""
    missing = [(raw, p, names) for raw, p, names in referenced_files(path, **overrides) if not p.is_file()]
    if missing:
        lines = []
        for raw, p, names in missing:
            how = f" (set it with {', '.join(n + '=...' for n in names)})" if names else ""
            lines.append(f"  {p}  [from '{raw}']{how}")
        raise SkinrenderError(f"scene '{path}' references file(s) that do not exist:\n" + "\n".join(lines))


def register_plugins() -> None:
    """Register ``prb_fwd`` and, if that module is present, the ``skin`` BSDF."""
    from skinrender.render.backend import current_variant
    from skinrender.render.integrator import register_integrators

    register_integrators()
    try:
        from skinrender.render.skin_bsdf import register_skin_bsdf
    except ImportError:  # the skin BSDF is optional for scenes that do not use it
        return
    from skinrender.render import skin_bsdf

    if skin_bsdf.get_default_lut() is None:
        # First use on a fresh machine: build the cached spectral LUT (about a minute, with a progress bar)
        # rather than failing; `skinrender build-lut` rebuilds it on demand.
        from skinrender.optics.lut import load_lut

        skin_bsdf.set_default_lut(load_lut(build_if_missing=True))
    register_skin_bsdf(variant=current_variant())  # keep the variant already chosen


def load_scene(path: str | os.PathLike, *, variant: str | None = None, **overrides: Any):
    """Load a scene XML with ``$parameter`` overrides; return the ``mi.Scene``.

    Raises :class:`SkinrenderError` for a missing scene or referenced file,
    an unknown parameter, an unknown variant or missing libLLVM, or any scene
    Mitsuba refuses (with Mitsuba's message).
    """
    from skinrender.render.backend import choose_variant, mitsuba

    choose_variant(variant)  # unknown variant / missing libLLVM -> SkinrenderError before any work
    path = Path(path)
    if not path.is_file():
        raise SkinrenderError(f"scene file '{path}' not found; give the path of a Mitsuba 3 scene XML")
    defaults = scene_defaults(path)
    unknown = sorted(set(overrides) - set(defaults))
    if unknown:
        raise SkinrenderError(
            f"scene '{path}' has no parameter(s) {unknown}; it declares: {', '.join(sorted(defaults)) or 'none'}")
    check_referenced_files(path, **overrides)
    mi = mitsuba(variant)
    register_plugins()
    try:
        return mi.load_file(str(path), **{k: str(v) for k, v in overrides.items()})
    except Exception as exc:  # Mitsuba raises RuntimeError with its parser/plugin message
        msg = str(exc).strip()
        raise SkinrenderError(f"Mitsuba could not load scene '{path}':\n{msg}\n"
                              "fix the scene file or the parameters passed to it") from exc


def chart_overrides() -> dict[str, float]:
    """Melanin volume fractions of the six chart patches from :data:`skinrender.optics.lut.FITZPATRICK_MELANIN`.

    Returns ``{}`` when that table is not available (the XML defaults, the
    same published values, are used then).
    """
    try:
        from skinrender.optics.lut import FITZPATRICK_MELANIN
    except ImportError:
        return {}
    if isinstance(FITZPATRICK_MELANIN, dict):
        order = ("I", "II", "III", "IV", "V", "VI")
        if set(FITZPATRICK_MELANIN) != set(order):
            raise SkinrenderError(f"FITZPATRICK_MELANIN keys {sorted(FITZPATRICK_MELANIN)} are not types I-VI")
        vals = [FITZPATRICK_MELANIN[k] for k in order]
    else:
        vals = list(FITZPATRICK_MELANIN)
    if len(vals) != 6:
        raise SkinrenderError(f"FITZPATRICK_MELANIN has {len(vals)} entries; the chart has six patches (I-VI)")
    return {f"melanin_{i + 1}": float(v) for i, v in enumerate(vals)}


def parse_resolution(text: str) -> tuple[int, int]:
    """``"64x48"`` -> ``(64, 48)``.

    >>> parse_resolution("64x48")
    (64, 48)
    """
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", str(text))
    if not m or int(m.group(1)) < 1 or int(m.group(2)) < 1:
        raise SkinrenderError(f"resolution '{text}' is not WIDTHxHEIGHT with positive integers (e.g. 128x96)")
    return int(m.group(1)), int(m.group(2))
