"""Mitsuba 3 ``skin`` BSDF: a rough dielectric surface over a layered-skin diffuse base.

The plugin is registered only by an explicit call to :func:`register_skin_bsdf`
(nothing happens at import time, and importing this module does not import
Mitsuba).  After registration it is usable from scene XML
(``<bsdf type="skin" id="face">``) and from ``mi.load_dict({"type": "skin", ...})``.

Model
-----
With ``F(mu)`` the unpolarised Fresnel reflectance of the air/skin interface
(relative index ``eta``, :func:`fresnel_dielectric`) scaled by the ``specular``
weight ``s`` (``F_s = s F``), ``mu_i = cos theta_i``, ``mu_o = cos theta_o``:

* glossy lobe, Torrance-Sparrow/Walter microfacet reflection with a GGX
  distribution of roughness ``alpha`` (B. Walter, S. Marschner, H. Li,
  K. Torrance, "Microfacet models for refraction through rough surfaces",
  EGSR 2007, eq. 20)::

      f_s(wi, wo) = F_s(wi . h) D(h) G(wi, wo, h) / (4 mu_i mu_o),   h = (wi + wo)/|wi + wo|

* diffuse base, whose normal-incidence directional-hemispherical albedo is the
  layered-skin diffuse reflectance ``R_d(lambda; melanin, blood, so2)`` looked
  up in the skin LUT, coupled to the interface as in the energy-conserving
  coupled specular-matte model of C. Kelemen and L. Szirmay-Kalos, "A
  microfacet based coupled specular-matte BRDF model with importance
  sampling", Eurographics 2001 short papers (there with the specular albedo;
  here with the interface Fresnel transmittance, cf. also Ashikhmin & Shirley,
  "An anisotropic Phong BRDF model", JGT 5(2) 2000, whose diffuse term carries
  the same ``(1 - F(mu_i))(1 - F(mu_o))`` shape)::

      f_d(wi, wo) = R_d / pi * (1 - F_s(mu_i)) / (1 - F_s(1)) * (1 - F_s(mu_o)) / (1 - Fbar_s)

  ``Fbar = 2 int_0^1 F(mu) mu dmu`` is the hemispherical (diffuse) Fresnel
  reflectance of the interface, so the outgoing factor integrates to one over
  the cosine-weighted hemisphere and the directional albedo of the base at
  normal incidence is exactly ``R_d`` (the LUT already includes the boundary
  losses, so ``R_d <= 1 - F(1)`` and the total albedo is at most
  ``albedo_s(mu_i) + (1 - F_s(mu_i))``).  With ``specular = 0`` the model is
  exactly Lambertian with albedo ``R_d`` (the built-in ``diffuse`` plugin).

Pulse (time-varying haemoglobin)
-------------------------------
``k = amplitude * perfusion(uv) * pulse`` (clamped to ``k >= -0.99``)::

      blood(uv, t) = blood_0(uv) * (1 + k)
      so2(uv, t)   = (blood_0 so2_0 + dblood so2_arterial) / (blood_0 + dblood)
                   = (so2_0 + k so2_arterial) / (1 + k)

The pulsatile blood is arterial.  ``pulse`` is the frame's pulse value p(t)
(unitless, positive at systole: more blood, darker skin, most in the green).

Sign convention: ``pulse > 0`` adds blood, so radiance goes *down*; the
photo-side composition must use the same sign.

In-kernel LUT
-------------
The 4-D table ``R_d(wavelength, melanin, blood, so2)`` lives in one Dr.Jit
buffer read with ``dr.gather`` and interpolated by hand (:class:`PackedLUT`).
``lut_mode="fast"`` (default): multilinear in all four axes, node values as
16-bit normalised integers with the four (blood, so2) corners packed in one
64-bit word (4 gathers per wavelength, 16 per lookup; rounding error at most
7.7e-6 of the table's range).  ``lut_mode="exact"``:
multilinear in all four axes on float32 nodes (16 gathers per wavelength).
The gathered values carry no gradient; the interpolation weights do, so
forward/reverse derivatives w.r.t. ``pulse`` (through blood and so2) work.
Queries outside the table are clamped to its range (zero derivative there).

What the kernel reads depends on which chromophore inputs are textures (chosen
when the BSDF is built and again in ``parameters_changed``; same values as the
4-D lookup in every case, see the tests):

* none (melanin, blood, so2, perfusion all constants): the chromophores are one
  point per frame, so the spectrum ``R_d(lambda_i)`` on the wavelength nodes and
  its partial derivatives in blood and so2 are computed on the host
  (:func:`spectrum_tables`) and the kernel interpolates it linearly in
  wavelength (2 gathers per wavelength); the derivative terms are traced only
  when blood or so2 carry a gradient;
* melanin constant: the 3-D slice at that melanin (:meth:`PackedLUT.melanin_slice`,
  2 gathers per wavelength in "fast" mode, 8 in "exact");
* otherwise (or when the constant melanin itself carries a gradient) the 4-D table.

Mitsuba's ``path`` integrator calls ``eval_pdf`` (emitter sample) and ``sample``
at each interaction, both needing ``R_d``; the table is read without the
caller's mask (indices are clamped, NaN-safe) and, inside the integrator's
symbolic loop, the textures under ``si.is_valid()``, so the two lookups are the
same expressions and Dr.Jit's value numbering emits them once.

Units of the Mitsuba properties (Mitsuba property names have no unit suffix):
``melanin`` epidermal melanosome volume fraction [0-1]; ``blood`` dermal blood
volume fraction [0-1]; ``so2`` haemoglobin oxygen saturation of the baseline
blood [0-1]; ``perfusion`` unitless weight [0-1] of the pulsatile change;
``roughness`` GGX alpha (unitless); ``eta`` relative refractive index;
``pulse`` unitless; ``amplitude`` relative blood change per unit pulse;
``so2_arterial`` [0-1]; ``specular`` unitless weight of the interface
reflectance (1 physical, 0 disables the interface); ``lut_mode`` "fast" or
"exact"; ``lut_file`` path of a LUT file (else the default LUT of
:func:`register_skin_bsdf`).  Textures: a float or a
nested texture dict (e.g. ``{"type": "bitmap", "data": mi.TensorXf(...),
"raw": True}``); bitmaps of physical maps must use ``raw=True``, they are read
with ``eval_1`` at the surface UV.
"""

from __future__ import annotations

import functools
import itertools
import math
import threading
from pathlib import Path
from typing import Any

import numpy as np

from skinrender.errors import SkinrenderError
from skinrender.physio.blood import DEFAULT_AMPLITUDE, DEFAULT_SO2_ARTERIAL, K_MIN, effective_blood_so2
from skinrender.optics import layers as _layers

__all__ = [
    "PLUGIN_NAME",
    "register_skin_bsdf",
    "is_registered",
    "set_default_lut",
    "get_default_lut",
    "fresnel_dielectric",
    "hemispherical_fresnel",
    "pack_lut",
    "PackedLUT",
    "spectrum_tables",
    "DEFAULT_ETA",
    "DEFAULT_ROUGHNESS",
    "DEFAULT_SO2",
    "DEFAULT_MELANIN",
    "DEFAULT_BLOOD",
    "DIFFUSE_SAMPLING_ALBEDO",
]

#: Name of the plugin in scene XML / ``mi.load_dict``.
PLUGIN_NAME = "skin"

#: Relative refractive index of the skin surface.  Ding et al., "Refractive
#: indices of human skin tissues at eight wavelengths and estimated dispersion
#: relations between 300 and 1600 nm", Phys. Med. Biol. 51 (2006) 1479, measure
#: about 1.43-1.44 (epidermis) and 1.38-1.40 (dermis) in the visible; the skin
#: LUT models its boundary with n = 1.4, and the specular lobe uses the same
#: value by default (``lut.params['n_tissue']``-style entries win when present).
DEFAULT_ETA = 1.4

#: GGX roughness (alpha) of the skin surface.  Weyrich et al., "Analysis of
#: human faces using a measurement-based skin reflectance model", ACM TOG 25(3)
#: (SIGGRAPH 2006), fit Torrance-Sparrow (Beckmann) roughness m of roughly
#: 0.2-0.5 over face regions; 0.35 is a mid value (Beckmann m ~ GGX alpha for
#: the lobe width, Walter et al. 2007).
DEFAULT_ROUGHNESS = 0.35

#: Oxygen saturation of the (mixed arterio-venous) baseline dermal blood: the skin
#: model's own default (``skinrender.optics.layers.DEFAULT_SO2``, Guyton & Hall), so the
#: BSDF and the colour analysis cannot drift apart.
DEFAULT_SO2 = _layers.DEFAULT_SO2

#: Default epidermal melanosome volume fraction: Fitzpatrick type I of the skin model
#: (``skinrender.optics.layers.FITZPATRICK_MELANIN``, after Jacques 2013).
DEFAULT_MELANIN = _layers.FITZPATRICK_MELANIN["I"]

#: Default dermal blood volume fraction: the skin model's
#: (``skinrender.optics.layers.DEFAULT_BLOOD_FRACTION``, after Meglinski & Matcher 2002).
DEFAULT_BLOOD = _layers.DEFAULT_BLOOD_FRACTION

#: Albedo assumed for the diffuse lobe when choosing which lobe to sample:
#: P(specular) = F_s(mu_i) / (F_s(mu_i) + (1 - F_s(mu_i)) * 0.5).  Affects only
#: variance, never the expected value (the pdf is the same mixture).
DIFFUSE_SAMPLING_ALBEDO = 0.5

#: Default kernel representation of the LUT (see :class:`PackedLUT`): "fast" or "exact".
_LUT_MODE = "fast"



# ---------------------------------------------------------------------------
# numpy helpers (no Mitsuba needed)
# ---------------------------------------------------------------------------

def fresnel_dielectric(cos_theta_i, eta: float) -> np.ndarray:
    """Unpolarised Fresnel reflectance of a dielectric interface (numpy).

    ``F = (r_s^2 + r_p^2) / 2`` with ``r_s = (mu_i - eta mu_t)/(mu_i + eta mu_t)``,
    ``r_p = (eta mu_i - mu_t)/(eta mu_i + mu_t)``, ``mu_t = sqrt(1 - (1 - mu_i^2)/eta^2)``
    (M. Born and E. Wolf, Principles of Optics, 7th ed., sec. 1.5.2), for light
    arriving from the outside (``eta = n_inside / n_outside > 1``); total
    internal reflection gives 1.  Same formula as ``mi.fresnel``.
    """
    mu_i = np.clip(np.abs(np.asarray(cos_theta_i, dtype=np.float64)), 0.0, 1.0)
    sin2_t = (1.0 - mu_i**2) / eta**2
    tir = sin2_t >= 1.0
    mu_t = np.sqrt(np.clip(1.0 - sin2_t, 0.0, 1.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        rs = (mu_i - eta * mu_t) / (mu_i + eta * mu_t)
        rp = (eta * mu_i - mu_t) / (eta * mu_i + mu_t)
    f = 0.5 * (rs**2 + rp**2)
    return np.where(tir, 1.0, np.nan_to_num(f, nan=1.0))


@functools.lru_cache(maxsize=64)
def hemispherical_fresnel(eta: float, n: int = 256) -> float:
    """Diffuse (cosine-weighted hemispherical) Fresnel reflectance ``Fbar``.

    ``Fbar = 2 int_0^1 F(mu) mu dmu`` (D. B. Judd, "Fresnel reflection of
    diffusely incident light", J. Res. Natl. Bur. Stand. 29 (1942) 329), by
    Gauss-Legendre quadrature with ``n`` nodes.  For ``eta = 1.5`` it is 0.092.
    """
    x, w = np.polynomial.legendre.leggauss(n)
    mu = 0.5 * (x + 1.0)
    return float(np.sum(w * 0.5 * 2.0 * fresnel_dielectric(mu, eta) * mu))


_AXES = ("wavelength_nm", "melanin_fraction", "blood_fraction", "so2")


def _validate_lut(lut) -> list[np.ndarray]:
    missing = [a for a in _AXES + ("reflectance",) if not hasattr(lut, a)]
    if missing:
        raise SkinrenderError(
            f"skin BSDF: the LUT object lacks {', '.join(missing)}; pass a "
            "skinrender.optics.lut.SkinLUT (load_lut()) or an object with the same attributes")
    axes = [np.asarray(getattr(lut, a), dtype=np.float64).ravel() for a in _AXES]
    refl = np.asarray(lut.reflectance, dtype=np.float64)
    shape = tuple(len(a) for a in axes)
    if refl.shape != shape:
        raise SkinrenderError(
            f"skin BSDF: LUT reflectance has shape {refl.shape}, expected {shape} "
            "(wavelength, melanin, blood, so2); rebuild the LUT")
    for name, a in zip(_AXES, axes):
        if len(a) < 1 or not np.all(np.isfinite(a)) or np.any(np.diff(a) <= 0):
            raise SkinrenderError(f"skin BSDF: LUT axis {name} must be finite and strictly ascending")
    if not np.all(np.isfinite(refl)) or refl.min() < 0.0 or refl.max() > 1.0:
        raise SkinrenderError("skin BSDF: LUT reflectance must be finite and within [0, 1]; rebuild the LUT")
    return axes


def _is_uniform(a: np.ndarray) -> bool:
    d = np.diff(a)
    return len(d) == 0 or bool(np.allclose(d, d[0], rtol=1e-5, atol=0.0))


#: Largest auxiliary index table of a non-uniform axis (entries).
_MAX_AUX = 1 << 16


def _aux_index(a: np.ndarray):
    """Inverse-map table of a non-uniform ascending axis ``a``.

    A uniform auxiliary grid of ``K`` cells (``h = (a[-1] - a[0]) / K`` no larger
    than the smallest step of ``a``, so an auxiliary cell holds at most one node)
    stores ``idx[k]``, the cell of ``a`` that contains the auxiliary cell's left
    edge.  The kernel finds the cell of ``x`` as ``i = idx[k]``, plus one when
    ``x >= a[i + 1]``: the same cell as ``searchsorted`` (4 gathers, exact).
    """
    d = np.diff(a)
    K = int(math.ceil((a[-1] - a[0]) / d.min() * 1.0001)) + 1
    if K > _MAX_AUX:
        raise SkinrenderError(
            f"skin BSDF: a LUT axis with {len(a)} nodes has steps from {d.min():g} to {d.max():g}; "
            f"more than {_MAX_AUX} index cells would be needed: use a smoother grid")
    h = (a[-1] - a[0]) / K
    edges = a[0] + h * np.arange(K)
    idx = np.clip(np.searchsorted(a, edges, side="right") - 1, 0, len(a) - 2).astype(np.uint32)
    return K, h, idx


class PackedLUT:
    """The skin LUT as the kernel reads it (numpy side), in one of two modes.

    Axes (wavelength_nm, melanin_fraction, blood_fraction, so2) keep the LUT's
    nodes (a non-uniform wavelength axis is resampled to a uniform one with its
    smallest step).  Uniform axes are indexed arithmetically; non-uniform ones
    (e.g. the geometric blood axis) through :func:`_aux_index` (exact cell, then
    the linear fraction ``t = (x - a_i) / (a_{i+1} - a_i)``, as ``SkinLUT.lookup``).
    Out-of-range queries are clamped to the table.

    ``mode="fast"`` (default): node values as 16-bit unsigned normalised integers
    ``q = round((R - lo) / (hi - lo) * 65535)`` (``lo``, ``hi``: the table's
    range); the four (blood, so2) corners of a cell are packed in one 64-bit
    word, laid out (melanin, blood-1, so2-1, wavelength): 4 gathers per
    wavelength (2 wavelength nodes x 2 melanin nodes), multilinear in all four
    axes.  Deviation from "exact": at most ``(hi - lo) / 131070`` (rounding).

    ``mode="exact"``: float32 nodes in (melanin, blood, so2, wavelength) order,
    16 gathers per wavelength.

    ``reflectance`` (W, M, B, S) holds the node values the kernel sees (after
    quantisation), so :meth:`lookup` is the kernel's numpy reference.
    :meth:`melanin_slice` gives the 3-D table at one melanin value (same layout,
    melanin axis of one node), used when melanin is a constant.
    """

    def __init__(self, lut, mode: str | None = None):
        mode = mode or _LUT_MODE
        if mode not in ("fast", "exact"):
            raise SkinrenderError(f"skin BSDF: lut_mode must be 'fast' or 'exact', not {mode!r}")
        axes = _validate_lut(lut)
        refl = np.asarray(lut.reflectance, dtype=np.float64)
        for d, a in enumerate(axes):  # a single node: repeat it (constant along that axis)
            if len(a) == 1:
                axes[d] = np.array([a[0], a[0] + 1.0])
                refl = np.repeat(refl, 2, axis=d)
        wl = axes[0]
        if not _is_uniform(wl):
            n = min(int(math.ceil((wl[-1] - wl[0]) / np.diff(wl).min() - 1e-9)) + 1, 4096)
            new = np.linspace(wl[0], wl[-1], n)
            refl = np.stack([np.apply_along_axis(lambda r: np.interp(new, wl, r), 0, refl[:, i])
                             for i in range(refl.shape[1])], axis=1)
            axes[0] = new
        self.mode = mode
        self.melanin_fixed = None
        self._source = refl.astype(np.float32)  # (W, M, B, S) before quantisation: melanin slices
        self._slices: dict = {}
        self._pack(axes, self._source)

    def _pack(self, axes, refl):
        """Index the axes and store ``refl`` (W, M, B, S) in this object's kernel layout."""
        mode = self.mode
        self.axes = axes
        self.count = [len(a) for a in axes]
        self.uniform = [True] + [_is_uniform(a) for a in axes[1:]]
        self.origin = [float(a[0]) for a in axes]
        self.step = [float(a[1] - a[0]) if len(a) > 1 else 1.0 for a in axes]
        self.aux = [None] + [None if u else _aux_index(a) for u, a in zip(self.uniform[1:], axes[1:])]
        W, M, B, S = self.count
        mbsw = np.moveaxis(refl, 0, -1)  # (M, B, S, W), wavelength fastest
        if mode == "exact":
            self.reflectance = np.asarray(refl, dtype=np.float32)
            self.data = np.ascontiguousarray(mbsw, dtype=np.float32).ravel()
            self.strides = [1, B * S * W, S * W, W]
            self.lo, self.scale = 0.0, 1.0
        else:
            lo, hi = float(refl.min()), float(refl.max())
            span = max(hi - lo, 1e-12)
            q = np.round((mbsw - lo) / span * 65535.0).astype(np.uint64)
            self.lo, self.scale = lo, span / 65535.0
            self.reflectance = np.moveaxis(q.astype(np.float64) * self.scale + lo, -1, 0)
            words = (q[:, :-1, :-1, :] | (q[:, :-1, 1:, :] << np.uint64(16))
                     | (q[:, 1:, :-1, :] << np.uint64(32)) | (q[:, 1:, 1:, :] << np.uint64(48)))
            self.data = np.ascontiguousarray(words, dtype=np.uint64).ravel()  # (M, B-1, S-1, W)
            self.strides = [1, (B - 1) * (S - 1) * W, (S - 1) * W, W]

    def melanin_slice(self, melanin: float) -> "PackedLUT":
        """The 3-D table ``R_d(wavelength, blood, so2)`` at one melanin value (a new PackedLUT).

        For a scene whose melanin is a constant (not a texture): the kernel then reads
        half as many nodes.  The slice is the linear interpolation in melanin, done here
        in float64 on the unquantised nodes, ``(1 - t) R[:, i] + t R[:, i + 1]``
        (``i, t = cell(1, melanin)``, clamped like the kernel), then stored in this
        object's mode: in "exact" mode it equals the 4-D multilinear lookup up to
        float32 rounding, in "fast" mode it is quantised to 16 bits over its own range
        (at most ``scale / 2`` from "exact", the same bound as the 4-D table).  The
        melanin axis of the slice has one node (``count[1] == 1``,
        ``melanin_fixed`` holds the value); :meth:`lookup` ignores its melanin argument.
        """
        if self.melanin_fixed is not None:
            raise SkinrenderError("skin BSDF: this table is already a melanin slice")
        melanin = float(melanin)
        hit = self._slices.get(melanin)
        if hit is not None:
            return hit
        i, t = self.cell(1, melanin)
        i, t = int(i), float(t)
        src = self._source
        sl = (1.0 - t) * src[:, i].astype(np.float64) + t * src[:, i + 1].astype(np.float64)
        out = PackedLUT.__new__(PackedLUT)
        out.mode = self.mode
        out.melanin_fixed = float(np.clip(melanin, self.axes[1][0], self.axes[1][-1]))
        out._source, out._slices = None, {}
        axes = list(self.axes)
        axes[1] = np.array([out.melanin_fixed])
        out._pack(axes, sl[:, None])
        with _lock:
            if len(self._slices) >= 8:  # a few recent values (e.g. melanin animated by params)
                self._slices.pop(next(iter(self._slices)))
            self._slices[melanin] = out
        return out

    def cell(self, d: int, x) -> tuple[np.ndarray, np.ndarray]:
        """(cell index, fraction) of ``x`` on axis ``d``, clamped (numpy)."""
        a = self.axes[d]
        x = np.clip(np.asarray(x, dtype=np.float64), a[0], a[-1])
        if len(a) == 1:  # collapsed axis (melanin slice)
            return np.zeros(x.shape, dtype=np.intp), np.zeros(x.shape)
        i = np.clip(np.searchsorted(a, x, side="right") - 1, 0, len(a) - 2)
        return i, (x - a[i]) / (a[i + 1] - a[i])

    def lookup(self, wavelength_nm, melanin, blood, so2) -> np.ndarray:
        """numpy reference of the kernel's multilinear lookup (same clamping)."""
        q = np.broadcast_arrays(*(np.asarray(x, dtype=np.float64) for x in (wavelength_nm, melanin, blood, so2)))
        it = [self.cell(d, q[d]) for d in range(4)]
        out = np.zeros(q[0].shape)
        for offs in itertools.product(*[(0, 1) if n > 1 else (0,) for n in self.count]):
            w = np.ones(q[0].shape)
            for (i, t), o in zip(it, offs):
                w = w * (t if o else 1.0 - t)
            out += w * self.reflectance[tuple(i + o for (i, _), o in zip(it, offs))]
        return out


def pack_lut(lut, mode: str | None = None) -> PackedLUT:
    """Build (or fetch from cache) the :class:`PackedLUT` of a SkinLUT-like object."""
    key = (id(lut), mode or _LUT_MODE)
    with _lock:
        hit = _pack_cache.get(key)
        if hit is not None and hit[0] is lut:
            return hit[1]
    packed = PackedLUT(lut, key[1])
    with _lock:
        _pack_cache[key] = (lut, packed)
    return packed


_lock = threading.Lock()
_pack_cache: dict = {}
_default_lut: Any = None
_registered: set[str] = set()
_classes: dict = {}
_device_tables: dict = {}


def set_default_lut(lut) -> None:
    """Set the LUT used by ``skin`` BSDFs that do not name a ``lut_file``.

    ``lut``: a SkinLUT-like object, a path to a LUT file (loaded with
    ``skinrender.optics.lut.load_lut(path)``), or None (use ``load_lut()``).
    """
    global _default_lut
    if lut is not None and not isinstance(lut, (str, Path)):
        _validate_lut(lut)
    _default_lut = lut


def get_default_lut():
    """The LUT (or path) set by :func:`set_default_lut`, or None when none is set yet."""
    return _default_lut


def _load_lut_file(path) -> Any:
    try:
        from skinrender.optics.lut import load_lut
    except ImportError as exc:  # pragma: no cover - depends on the checkout
        raise SkinrenderError(
            "skin BSDF: skinrender.optics.lut is not available; pass a SkinLUT-like object "
            "to register_skin_bsdf(lut=...)") from exc
    if path is None:
        return load_lut(build_if_missing=False)
    p = Path(path)
    if not p.exists():
        raise SkinrenderError(f"skin BSDF: LUT file {p} does not exist; build it with "
                              "skinrender.optics.lut.build_lut(path)")
    return load_lut(p, build_if_missing=False)


def _resolve_lut(lut_file: str | None):
    if lut_file:
        return _load_lut_file(lut_file)
    lut = _default_lut
    if lut is None or isinstance(lut, (str, Path)):
        lut = _load_lut_file(lut)
        set_default_lut(lut)
    return lut


# ---------------------------------------------------------------------------
# Mitsuba side (only touched after register_skin_bsdf())
# ---------------------------------------------------------------------------

def _device_table(mi, packed: PackedLUT):
    """(table, [None | (axis values, aux index) per axis]) as Dr.Jit arrays, cached."""
    key = (mi.variant(), id(packed))
    hit = _device_tables.get(key)
    if hit is None or hit[0] is not packed:
        buf = mi.UInt64(packed.data) if packed.mode == "fast" else mi.Float(packed.data)
        aux = [None if x is None else (mi.Float(packed.axes[d].astype(np.float32)), mi.UInt32(x[2]))
               for d, x in enumerate(packed.aux)]
        hit = (packed, (buf, aux))
        _device_tables[key] = hit
    return hit[1]


def spectrum_tables(packed: PackedLUT, melanin: float, blood: float, so2: float):
    """(R, dR/dblood, dR/dso2) on the wavelength nodes of ``packed`` at one chromophore point (numpy).

    ``R = packed.lookup(wavelength_nodes, melanin, blood, so2)``; the multilinear
    table is linear in blood (so2) inside a cell, so its partial derivative is the
    difference quotient over the cell ``(R(a_{i+1}) - R(a_i)) / (a_{i+1} - a_i)``,
    and zero outside the axis range (where the lookup clamps).
    """
    wl = packed.axes[0]
    r = packed.lookup(wl, melanin, blood, so2)
    derivs = []
    for d, x in ((2, blood), (3, so2)):
        a = packed.axes[d]
        if not a[0] <= x <= a[-1]:
            derivs.append(np.zeros_like(r))
            continue
        i = int(packed.cell(d, x)[0])
        q = [melanin, blood, so2]
        lo, hi = list(q), list(q)
        lo[d - 1], hi[d - 1] = a[i], a[i + 1]
        derivs.append((packed.lookup(wl, *hi) - packed.lookup(wl, *lo)) / (a[i + 1] - a[i]))
    return r, derivs[0], derivs[1]


def _spectrum_tables(mi, packed: PackedLUT, melanin: float, blood: float, so2: float):
    r, db, ds = spectrum_tables(packed, melanin, blood, so2)
    dev = [mi.Float(x.astype(np.float32)) for x in (r, db, ds)]
    return (*dev, packed.origin[0], 1.0 / packed.step[0], packed.count[0])


def _make_class(mi, dr):
    variant = mi.variant()
    if variant in _classes:
        return _classes[variant]
    if not mi.is_spectral or mi.is_polarized:
        raise SkinrenderError(
            f"skin BSDF needs an unpolarised spectral variant (e.g. llvm_ad_spectral), "
            f"not {variant}; use skinrender.render.backend.set_variant()")

    Flags = mi.BSDFFlags
    n_wl = dr.size_v(mi.UnpolarizedSpectrum)

    class SkinBSDF(mi.BSDF):
        """Python ``mi.BSDF`` implementing the model of :mod:`skinrender.render.skin_bsdf`."""

        def __init__(self, props):
            mi.BSDF.__init__(self, props)

            def num(name, default, lo=None, hi=None):
                v = float(props.get(name, default))
                if (lo is not None and v < lo) or (hi is not None and v > hi):
                    raise SkinrenderError(f"skin BSDF: '{name}' = {v} is outside [{lo}, {hi}]")
                return v

            lut_file = props.get("lut_file", "") if "lut_file" in props else ""
            self.lut = _resolve_lut(lut_file or None)
            lut_mode = props.get("lut_mode", _LUT_MODE) if "lut_mode" in props else _LUT_MODE
            self.packed = pack_lut(self.lut, str(lut_mode))
            self.table, self.aux = _device_table(mi, self.packed)

            self.melanin = props.get_texture("melanin", DEFAULT_MELANIN)
            self.blood = props.get_texture("blood", DEFAULT_BLOOD)
            self.so2 = props.get_texture("so2", DEFAULT_SO2)
            self.perfusion = props.get_texture("perfusion", 1.0)

            params = getattr(self.lut, "params", None) or {}
            eta_default = DEFAULT_ETA
            for key in ("n_tissue", "n_skin", "eta", "n"):
                if isinstance(params, dict) and isinstance(params.get(key), (int, float)):
                    eta_default = float(params[key])
                    break
            self.eta = num("eta", eta_default, 1.0 + 1e-6, 3.0)
            self.specular = num("specular", 1.0, 0.0, 1.0)
            # Interface constants (compile-time literals; change -> new kernel).
            self.f_normal = self.specular * float(fresnel_dielectric(1.0, self.eta))
            self.f_hemi = self.specular * hemispherical_fresnel(self.eta)

            # Differentiable per-frame parameters: opaque so new values do not recompile.
            self.alpha = mi.Float(num("roughness", DEFAULT_ROUGHNESS, 1e-4, 1.0))
            self.pulse = mi.Float(num("pulse", 0.0))
            self.amplitude = mi.Float(num("amplitude", DEFAULT_AMPLITUDE, 0.0))
            self.so2_arterial = mi.Float(num("so2_arterial", DEFAULT_SO2_ARTERIAL, 0.0, 1.0))
            self._make_opaque()
            self._update_tables()

            glossy = Flags.GlossyReflection | Flags.FrontSide
            diffuse = Flags.DiffuseReflection | Flags.FrontSide
            if self.melanin.is_spatially_varying() or self.blood.is_spatially_varying() \
                    or self.so2.is_spatially_varying() or self.perfusion.is_spatially_varying():
                glossy = glossy | Flags.SpatiallyVarying
                diffuse = diffuse | Flags.SpatiallyVarying
            self.m_components = [glossy, diffuse]
            self.m_flags = glossy | diffuse

        # -- parameters -------------------------------------------------------------
        def _make_opaque(self):
            dr.make_opaque(self.alpha, self.pulse, self.amplitude, self.so2_arterial)

        def traverse(self, callback):
            d = +mi.ParamFlags.Differentiable
            callback.put("pulse", self.pulse, d)
            callback.put("amplitude", self.amplitude, d)
            callback.put("so2_arterial", self.so2_arterial, d)
            callback.put("roughness", self.alpha, d)
            callback.put("melanin", self.melanin, d)
            callback.put("blood", self.blood, d)
            callback.put("so2", self.so2, d)
            callback.put("perfusion", self.perfusion, d)

        def parameters_changed(self, keys):
            self._make_opaque()
            self._update_tables()

        # -- chromophores and LUT ---------------------------------------------------
        def _update_tables(self):
            """Choose the table the kernel reads for the current (uniform) chromophores.

            * all of melanin, blood, so2 and perfusion constant (no textures): the
              chromophores are one point per frame, so the 1-D spectrum
              ``R_d(lambda_i) = lookup(lambda_i, melanin, blood(p), so2(p))`` on the
              LUT's wavelength nodes is computed here (again whenever a parameter such
              as ``pulse`` changes) with its partial derivatives ``dR_d/dblood`` and
              ``dR_d/dso2`` (exact for the multilinear table: it is linear in each
              axis inside a cell; zero where the query is clamped);
            * melanin constant: the 3-D slice of :meth:`PackedLUT.melanin_slice`;
            * otherwise the 4-D table.
            """
            self._spectrum = None
            self._slice = None
            if self.melanin.is_spatially_varying():
                return

            def value(x):
                return float(np.asarray(dr.detach(x), dtype=np.float64).ravel()[0])

            m = value(self.melanin.mean())
            textures = (self.blood, self.so2, self.perfusion)
            if not any(t.is_spatially_varying() for t in textures):
                b0, s0, perf = (value(t.mean()) for t in textures)
                blood, so2 = effective_blood_so2(b0, s0, perf, value(self.pulse), value(self.amplitude),
                                                 value(self.so2_arterial))
                self._spectrum = _spectrum_tables(mi, self.packed, m, float(blood), float(so2))
                return
            packed = self.packed.melanin_slice(m)
            self._slice = (packed,) + _device_table(mi, packed)

        def _chromophores(self, si, active):
            """(melanin, blood, so2) at the surface point, pulse applied."""
            melanin = self.melanin.eval_1(si, active)
            blood_0 = self.blood.eval_1(si, active)
            so2_0 = self.so2.eval_1(si, active)
            perfusion = self.perfusion.eval_1(si, active)
            k = dr.maximum(self.amplitude * perfusion * self.pulse, K_MIN)
            blood = blood_0 * (1.0 + k)
            so2 = dr.clip((so2_0 + k * self.so2_arterial) / (1.0 + k), 0.0, 1.0)
            return melanin, blood, so2

        @staticmethod
        def _node(u, n):
            """(cell index, fraction) of the node coordinate ``u`` clamped to [0, n - 1].

            NaN maps to 0, so unmasked gathers stay inside the table."""
            u = dr.minimum(dr.select(u > 0.0, u, 0.0), float(n - 1))
            i = dr.minimum(mi.UInt32(u), n - 2)
            return i, u - mi.Float(i)

        def _axis(self, p, aux, d, x):
            """(cell index, fraction) of ``x`` on LUT axis ``d`` of ``p`` (clamped to the table)."""
            if p.uniform[d]:
                return self._node((x - p.origin[d]) * (1.0 / p.step[d]), p.count[d])
            values, index = aux[d]
            K, h, _ = p.aux[d]
            x = dr.minimum(dr.select(x > p.origin[d], x, p.origin[d]), float(p.axes[d][-1]))
            k = dr.minimum(mi.UInt32((x - p.origin[d]) * (1.0 / h)), K - 1)
            i = dr.gather(mi.UInt32, index, k)
            up = (x >= dr.gather(mi.Float, values, i + 1)) & (i < p.count[d] - 2)
            i = dr.select(up, i + 1, i)
            a0 = dr.gather(mi.Float, values, i)
            a1 = dr.gather(mi.Float, values, i + 1)
            return i, dr.clip((x - a0) / (a1 - a0), 0.0, 1.0)

        def _spectrum_lookup(self, si, blood, so2):
            """R_d from the per-frame spectrum (uniform chromophores), linear in wavelength.

            ``R_d = R(lambda) + (blood - detach(blood)) dR/dblood + (so2 - detach(so2)) dR/dso2``:
            the added terms are exactly zero in value and carry the derivative w.r.t.
            pulse, amplitude, so2_arterial and the texture values (traced only when
            one of them has a gradient)."""
            r0, d_blood, d_so2, w0, inv_dw, nw = self._spectrum
            ad = dr.grad_enabled(blood) or dr.grad_enabled(so2)
            out = []
            for j in range(n_wl):
                iw, tw = self._node((si.wavelengths[j] - w0) * inv_dw, nw)

                def at(table):
                    return dr.lerp(dr.gather(mi.Float, table, iw), dr.gather(mi.Float, table, iw + 1), tw)

                r = at(r0)
                if ad:
                    r = dr.fma(blood - dr.detach(blood), at(d_blood), r)
                    r = dr.fma(so2 - dr.detach(so2), at(d_so2), r)
                out.append(r)
            return mi.UnpolarizedSpectrum(*out)

        def _reflectance(self, si, active):
            """R_d at the ray's wavelengths: mi.UnpolarizedSpectrum.

            The reads do not depend on the caller's mask: textures are read where the
            interaction is valid and the table (whose indices are always clamped into
            range) unmasked, so the identical lookups of ``eval_pdf`` and ``sample`` at
            one interaction (the path tracer calls both) are merged into one by Dr.Jit's
            value numbering; lanes outside ``active`` are discarded by the callers.
            Inside a symbolic trace (an integrator's loop) the textures are read where
            ``si.is_valid()`` rather than under the caller's mask, for the same reason;
            outside one (a direct call, e.g. on a hand-made interaction whose ``t`` is
            infinite) under ``active``."""
            tex_active = si.is_valid() if dr.flag(dr.JitFlag.SymbolicScope) else active
            melanin, blood, so2 = self._chromophores(si, tex_active)
            if self._spectrum is not None and not dr.grad_enabled(melanin):
                return self._spectrum_lookup(si, blood, so2)
            if self._slice is not None and not dr.grad_enabled(melanin):
                p, table, aux = self._slice  # constant melanin: 3-D slice
            else:
                p, table, aux = self.packed, self.table, self.aux
            collapsed = p.count[1] == 1
            (ib, tb), (i_s, ts) = self._axis(p, aux, 2, blood), self._axis(p, aux, 3, so2)
            base = ib * p.strides[2] + i_s * p.strides[3]
            if not collapsed:
                im, tm = self._axis(p, aux, 1, melanin)
                base = base + im * p.strides[1]
            inv_dw, w0, nw = 1.0 / p.step[0], p.origin[0], p.count[0]
            out = []
            if p.mode == "fast":
                # melanin nodes; the (blood, so2) corners are packed in one word
                rows = (base,) if collapsed else (base, base + p.strides[1])
                lo, scale = p.lo, p.scale
                for j in range(n_wl):
                    iw, tw = self._node((si.wavelengths[j] - w0) * inv_dw, nw)
                    vals = []
                    for r in rows:
                        for dw in (0, 1):
                            word = dr.gather(mi.UInt64, table, r + iw + dw)
                            w_lo, w_hi = mi.UInt32(word & 0xFFFFFFFF), mi.UInt32(word >> 32)
                            q00, q01 = mi.Float(w_lo & 0xFFFF), mi.Float(w_lo >> 16)  # (b, s), (b, s+1)
                            q10, q11 = mi.Float(w_hi & 0xFFFF), mi.Float(w_hi >> 16)  # (b+1, s), (b+1, s+1)
                            vals.append(dr.lerp(dr.lerp(q00, q01, ts), dr.lerp(q10, q11, ts), tb))
                    v = dr.lerp(vals[0], vals[1], tw)
                    if not collapsed:
                        v = dr.lerp(v, dr.lerp(vals[2], vals[3], tw), tm)
                    out.append(dr.fma(v, scale, lo))
                return mi.UnpolarizedSpectrum(*out)
            corners = [base + (dm * p.strides[1] + db * p.strides[2] + ds * p.strides[3])
                       for dm, db, ds in itertools.product((0,) if collapsed else (0, 1), (0, 1), (0, 1))]
            weights = (ts, tb) if collapsed else (ts, tb, tm)
            for j in range(n_wl):
                iw, tw = self._node((si.wavelengths[j] - w0) * inv_dw, nw)
                vals = [dr.lerp(dr.gather(mi.Float, table, c + iw),
                                dr.gather(mi.Float, table, c + iw + 1), tw) for c in corners]
                # corners ordered (m, b, s) with s fastest: reduce s, then b, then m
                for t in weights:
                    vals = [dr.lerp(vals[2 * c], vals[2 * c + 1], t) for c in range(len(vals) // 2)]
                out.append(vals[0])
            return mi.UnpolarizedSpectrum(*out)

        # -- interface ---------------------------------------------------------------
        def _fresnel(self, cos_theta):
            return self.specular * mi.fresnel(cos_theta, self.eta)[0]

        def _lobes(self, ctx):
            has_spec = self.specular > 0.0 and ctx.is_enabled(Flags.GlossyReflection, 0)
            has_diff = ctx.is_enabled(Flags.DiffuseReflection, 1)
            return has_spec, has_diff

        def _p_spec(self, f_i, has_spec, has_diff):
            if not has_spec:
                return mi.Float(0.0)
            if not has_diff:
                return mi.Float(1.0)
            return f_i / (f_i + (1.0 - f_i) * DIFFUSE_SAMPLING_ALBEDO)

        def _distr(self):
            return mi.MicrofacetDistribution(mi.MicrofacetType.GGX, self.alpha, True)

        def _eval_pdf(self, ctx, si, wo, active, refl=None):
            """(f cos_o, pdf); ``refl``: R_d already looked up at ``si`` (or None)."""
            cos_i = mi.Frame3f.cos_theta(si.wi)
            cos_o = mi.Frame3f.cos_theta(wo)
            active = active & (cos_i > 0.0) & (cos_o > 0.0)
            has_spec, has_diff = self._lobes(ctx)
            value = dr.zeros(mi.UnpolarizedSpectrum)
            pdf = mi.Float(0.0)
            f_i = self._fresnel(cos_i) if self.specular > 0.0 else mi.Float(0.0)
            p_s = self._p_spec(f_i, has_spec, has_diff)
            if has_spec:
                distr = self._distr()
                h = dr.normalize(si.wi + wo)
                d = distr.eval(h)
                g = distr.G(si.wi, wo, h)
                f_h = self._fresnel(dr.dot(si.wi, h))
                value += f_h * d * g / (4.0 * cos_i)  # f_s * cos_o
                pdf_s = d * distr.smith_g1(si.wi, h) / (4.0 * cos_i)
                pdf += p_s * dr.select(dr.dot(wo, h) > 0.0, pdf_s, 0.0)
            if has_diff:
                if refl is None:
                    refl = self._reflectance(si, active)
                coupling = 1.0
                if self.specular > 0.0:
                    coupling = ((1.0 - f_i) * (1.0 - self._fresnel(cos_o))
                                * (1.0 / ((1.0 - self.f_normal) * (1.0 - self.f_hemi))))
                value += refl * (coupling * cos_o * dr.inv_pi)
                pdf += (1.0 - p_s) * mi.warp.square_to_cosine_hemisphere_pdf(wo)
            return dr.select(active, value, 0.0), dr.select(active, pdf, 0.0)

        def eval(self, ctx, si, wo, active=True):
            return self._eval_pdf(ctx, si, wo, active)[0]

        def pdf(self, ctx, si, wo, active=True):
            cos_i = mi.Frame3f.cos_theta(si.wi)
            cos_o = mi.Frame3f.cos_theta(wo)
            active = active & (cos_i > 0.0) & (cos_o > 0.0)
            has_spec, has_diff = self._lobes(ctx)
            f_i = self._fresnel(cos_i) if self.specular > 0.0 else mi.Float(0.0)
            p_s = self._p_spec(f_i, has_spec, has_diff)
            pdf = mi.Float(0.0)
            if has_spec:
                distr = self._distr()
                h = dr.normalize(si.wi + wo)
                pdf_s = distr.eval(h) * distr.smith_g1(si.wi, h) / (4.0 * cos_i)
                pdf += p_s * dr.select(dr.dot(wo, h) > 0.0, pdf_s, 0.0)
            if has_diff:
                pdf += (1.0 - p_s) * mi.warp.square_to_cosine_hemisphere_pdf(wo)
            return dr.select(active, pdf, 0.0)

        def eval_pdf(self, ctx, si, wo, active=True):
            return self._eval_pdf(ctx, si, wo, active)

        def _sample(self, ctx, si, sample1, sample2, active, refl=None):
            cos_i = mi.Frame3f.cos_theta(si.wi)
            active = active & (cos_i > 0.0)
            has_spec, has_diff = self._lobes(ctx)
            bs = dr.zeros(mi.BSDFSample3f)
            if not (has_spec or has_diff):
                return bs, dr.zeros(mi.UnpolarizedSpectrum)
            f_i = self._fresnel(cos_i) if self.specular > 0.0 else mi.Float(0.0)
            p_s = self._p_spec(f_i, has_spec, has_diff)
            wo = mi.warp.square_to_cosine_hemisphere(sample2)
            sel_spec = mi.Bool(False)
            if has_spec:
                sel_spec = sample1 < p_s
                m = self._distr().sample(si.wi, sample2)[0]
                wo = dr.select(sel_spec, mi.reflect(si.wi, m), wo)
            value, pdf = self._eval_pdf(ctx, si, wo, active, refl)
            bs.wo = wo
            bs.pdf = pdf
            bs.eta = 1.0
            bs.sampled_component = dr.select(sel_spec, mi.UInt32(0), mi.UInt32(1))
            bs.sampled_type = dr.select(sel_spec, mi.UInt32(+Flags.GlossyReflection),
                                        mi.UInt32(+Flags.DiffuseReflection))
            active = active & (pdf > 0.0)
            return bs, dr.select(active, value / pdf, 0.0)

        def sample(self, ctx, si, sample1, sample2, active=True):
            return self._sample(ctx, si, sample1, sample2, active)

        def eval_pdf_sample(self, ctx, si, wo, sample1, sample2, active=True):
            """eval_pdf(wo) and sample() sharing one LUT lookup.

            Mitsuba's ``path`` integrator does not reach this override (it calls
            ``eval_pdf`` and ``sample``, measured with mitsuba 3.9.1); there the two
            lookups are merged by value numbering instead (see :meth:`_reflectance`)."""
            refl = None
            if ctx.is_enabled(Flags.DiffuseReflection, 1):
                refl = self._reflectance(si, active & (mi.Frame3f.cos_theta(si.wi) > 0.0))
            value, pdf = self._eval_pdf(ctx, si, wo, active, refl)
            bs, weight = self._sample(ctx, si, sample1, sample2, active, refl)
            return value, pdf, bs, weight

        def eval_diffuse_reflectance(self, si, active=True):
            return self._reflectance(si, active)

        # -- attributes (AOVs) ------------------------------------------------------
        _ATTRS = ("blood", "blood_0", "so2", "melanin", "perfusion")

        def has_attribute(self, name, active=True):
            return name in self._ATTRS

        def eval_attribute_1(self, name, si, active=True):
            if name == "melanin":
                return self.melanin.eval_1(si, active)
            if name == "blood_0":
                return self.blood.eval_1(si, active)
            if name == "perfusion":
                return self.perfusion.eval_1(si, active)
            if name in ("blood", "so2"):
                _, blood, so2 = self._chromophores(si, active)
                return blood if name == "blood" else so2
            raise SkinrenderError(f"skin BSDF has no attribute '{name}'; choose one of {self._ATTRS}")

        def to_string(self):
            p = self.packed
            return (f"SkinBSDF[eta={self.eta}, specular={self.specular}, roughness={self.alpha}, "
                    f"pulse={self.pulse}, amplitude={self.amplitude}, so2_arterial={self.so2_arterial}, "
                    f"lut={p.count} lut_mode={p.mode}, melanin={self.melanin}, blood={self.blood}, "
                    f"so2={self.so2}, perfusion={self.perfusion}]")

    _classes[variant] = SkinBSDF
    return SkinBSDF


def register_skin_bsdf(lut=None, variant: str | None = None):
    """Register the ``skin`` BSDF with Mitsuba (idempotent) and return its class.

    ``lut``: SkinLUT-like object or path used by ``skin`` BSDFs without a
    ``lut_file`` property (None keeps the current default, which falls back to
    ``skinrender.optics.lut.load_lut()``).  ``variant``: passed to
    :func:`skinrender.render.backend.set_variant` (None: its automatic choice).
    """
    from skinrender.render.backend import set_variant

    mi = set_variant(variant)
    import drjit as dr

    if lut is not None:
        set_default_lut(lut)
    cls = _make_class(mi, dr)
    with _lock:
        if mi.variant() not in _registered:
            mi.register_bsdf(PLUGIN_NAME, lambda props: cls(props))
            _registered.add(mi.variant())
    return cls


def is_registered(variant: str | None = None) -> bool:
    """Whether :func:`register_skin_bsdf` ran for ``variant`` (default: the current one)."""
    if variant is None:
        from skinrender.render.backend import current_variant

        variant = current_variant()
    return variant in _registered
