r"""Composition of the Warm Bodies technique, eqs. (1)-(3) of [McDuff2021].

.. math::

    C'_{xyt} = C_{xyt} + \gamma \, w_C \, M_{xy} \, \mathrm{Pulse}_t, \qquad C \in \{R, G, B\}

The paper leaves the units open; skinrender fixes them as follows (also in the README):

* ``C`` -- pixel values on the **8-bit code-value scale** (0-255) of the chosen
  encoding, held in float32.  ``space="srgb"`` (default, as the paper, which
  augments video frames as stored) adds the change to sRGB-encoded values;
  ``space="linear"`` decodes to linear light (IEC 61966-2-1), adds, re-encodes.
* ``M`` -- the perfusion mask in [0, 1] (1 = strongest perfusion).
* ``Pulse_t = -p(t)`` -- ``p`` is the blood-volume pulse of :mod:`skinrender.physio.pulse`
  (systole positive, zero mean, unit standard deviation).  More blood absorbs
  more light (hemoglobin), so the camera's intensity signal is the *negated*
  blood-volume pulse: skin gets darker at systole.  The weights ``w`` are the
  paper's positive magnitudes; the sign lives in ``Pulse_t``.
* ``gamma`` -- code values per unit pulse standard deviation per unit weight.
  Paper default 0.15: green at ``M = 1`` then swings by
  ``0.15 * 0.41 * pp(p)`` code values (about 0.2 for the data waveform, whose
  peak-to-peak is about 3.4 standard deviations), a fraction of a percent of a
  skin pixel, as in real faces.

:func:`gamma_for_green_percent` converts the physical amplitude -- the
peak-to-peak change of the green channel in percent of its value at ``M = 1`` --
into gamma.

>>> import numpy as np
>>> frame = np.full((1, 1, 3), 100.0, np.float32)
>>> m = np.ones((1, 1), np.float32)
>>> c = Composer(m, np.array([0.23, 0.41, 0.36]), gamma=0.15)
>>> out = c.apply(frame, pulse_t=2.0)
>>> [round(float(v), 4) for v in out[0, 0]]
[100.069, 100.123, 100.108]
"""

from __future__ import annotations

import numpy as np

from skinrender.colorimetry import decode_srgb, encode_srgb
from skinrender.errors import SkinrenderError

__all__ = [
    "PAPER_GAMMA",
    "Composer",
    "compose",
    "gamma_for_green_percent",
    "green_percent_for_gamma",
]

#: [McDuff2021] Sec. "Color Space": gamma = 0.15 "created variations ... similar to
#: those in uncompressed videos of real people"; Fig. 1/2 use 5x (0.75).
PAPER_GAMMA = 0.15

_CODE_MAX = 255.0
_TILE_ROWS = 32  # rows per tile: keeps the per-tile temporary in cache (see benchmarks/bench_compose.py)


class Composer:
    """Apply eqs. (1)-(3) frame by frame with a precomputed gain image.

    ``gain = gamma * w[None, None, :] * M[:, :, None]`` is computed once; each
    frame then costs one multiply-add, done in row tiles so the temporary stays
    in cache.

    Parameters
    ----------
    mask : (H, W) array in [0, 1]
    weights : (3,) colour weights (R, G, B)
    gamma : tuning parameter in code values per unit pulse (see module doc)
    space : ``"srgb"`` (add to encoded values) or ``"linear"`` (add in linear light)
    """

    def __init__(self, mask: np.ndarray, weights, gamma: float = PAPER_GAMMA, space: str = "srgb"):
        mask = np.asarray(mask, dtype=np.float32)
        if mask.ndim != 2:
            raise SkinrenderError(f"the perfusion mask must be 2-D (H, W), got shape {mask.shape}")
        if not np.all(np.isfinite(mask)) or mask.min() < 0 or mask.max() > 1:
            raise SkinrenderError("the perfusion mask must hold finite values in [0, 1]")
        w = np.asarray(weights, dtype=np.float64).reshape(-1)
        if w.shape != (3,) or not np.all(np.isfinite(w)):
            raise SkinrenderError(f"colour weights must be three finite numbers, got {weights!r}")
        if not np.isfinite(gamma) or gamma < 0:
            raise SkinrenderError(f"gamma must be a finite number >= 0, got {gamma}")
        if space not in ("srgb", "linear"):
            raise SkinrenderError(f"space must be 'srgb' or 'linear', got {space!r}")
        self.mask = mask
        self.weights = w
        self.gamma = float(gamma)
        self.space = space
        self.gain = (self.gamma * w.astype(np.float32))[None, None, :] * mask[:, :, None]
        self._tmp = np.empty((min(_TILE_ROWS, mask.shape[0]),) + self.gain.shape[1:], np.float32)

    def apply(self, frame: np.ndarray, pulse_t: float, out: np.ndarray | None = None) -> np.ndarray:
        """Return ``frame + pulse_t * gain`` (frame in code values 0-255, float32).

        ``pulse_t`` is the paper's ``Pulse_t`` (= -p(t), see module doc).  The result is
        not clipped: clipping happens at encoding time.
        """
        frame = np.asarray(frame)
        if frame.shape != self.gain.shape:
            raise SkinrenderError(f"frame shape {frame.shape} does not match the mask shape {self.gain.shape}")
        if self.space == "linear":
            lin = decode_srgb(frame.astype(np.float32) / _CODE_MAX, clip=False) * _CODE_MAX
            res = lin + np.float32(pulse_t) * self.gain
            return encode_srgb(np.clip(res, 0, None) / _CODE_MAX, clip=False) * _CODE_MAX
        if frame.dtype != np.float32:
            frame = frame.astype(np.float32)
        if out is None:
            out = np.empty_like(self.gain)
        s = np.float32(pulse_t)
        tmp = self._tmp
        h = frame.shape[0]
        for r0 in range(0, h, _TILE_ROWS):
            r1 = min(r0 + _TILE_ROWS, h)
            t = tmp[: r1 - r0]
            np.multiply(self.gain[r0:r1], s, out=t)
            np.add(frame[r0:r1], t, out=out[r0:r1])
        return out


def compose(frame: np.ndarray, mask: np.ndarray, weights, gamma: float, pulse_t: float, space: str = "srgb") -> np.ndarray:
    """One-shot form of eqs. (1)-(3): ``C' = C + gamma * w_C * M * Pulse_t``."""
    return Composer(mask, weights, gamma, space).apply(frame, pulse_t).copy()


def gamma_for_green_percent(percent_pp: float, green_value: float, weights, pulse_pp: float) -> float:
    """Gamma that makes the green channel swing ``percent_pp`` % peak-to-peak at ``M = 1``.

    ``gamma = (percent_pp / 100) * green_value / (w_G * pp(Pulse))`` with
    ``green_value`` the green code value the percentage refers to (skinrender uses
    the mask-weighted mean green of the skin) and ``pp(Pulse)`` the peak-to-peak of
    the unit-std pulse.  When ``w_G = 0`` (the red baseline) the strongest-weighted
    channel stands in for green.

    >>> round(gamma_for_green_percent(0.2, 120.0, [0.23, 0.41, 0.36], 3.4), 4)
    0.1722
    """
    w = np.asarray(weights, dtype=float)
    wc = w[1] if w[1] != 0 else w[np.argmax(np.abs(w))]
    if percent_pp <= 0 or not np.isfinite(percent_pp):
        raise SkinrenderError(f"the green amplitude must be a positive percentage, got {percent_pp}")
    if wc == 0 or pulse_pp <= 0 or green_value <= 0:
        raise SkinrenderError("cannot set a green amplitude: the weights, pulse or green level are zero")
    return float(percent_pp / 100.0 * green_value / (abs(wc) * pulse_pp))


def green_percent_for_gamma(gamma: float, green_value: float, weights, pulse_pp: float) -> float:
    """Inverse of :func:`gamma_for_green_percent` (for the sidecar)."""
    w = np.asarray(weights, dtype=float)
    wc = w[1] if w[1] != 0 else w[np.argmax(np.abs(w))]
    if green_value <= 0:
        return float("nan")
    return float(100.0 * gamma * abs(wc) * pulse_pp / green_value)
