"""Pulse waveforms p(t): a data-derived beat template, a sine baseline, HRV and
respiration, and a user's own recordings.

Convention (fixed for the whole package)
----------------------------------------
Every waveform this module returns is the **blood-volume pulse** p(t):

* unitless, **positive at systole** (more blood in the skin),
* **zero mean and unit standard deviation over the whole number of beats**
  that cover the requested times (from the onset of the beat containing
  ``min(t_s)`` to the end of the beat containing ``max(t_s)``, evaluated on a
  dense grid, not only at the frame times),
* so the sine baseline and the data waveform are matched in RMS amplitude
  (equal signal power); their peak-to-peak values differ and are reported in
  ``Pulse.params["peak_to_peak"]`` (a unit-std sine has 2*sqrt(2) = 2.83).

A camera or PPG sensor sees *less* light at systole (more absorbing blood), so
a measured intensity is proportional to ``-p(t)`` plus a constant.  The photo
animation applies that sign in one place,
:func:`skinrender.post.compose.intensity_pulse`.

Beats and phase
---------------
Beat ``k`` runs from its onset (foot) ``beat_times_s[k]`` to the next onset;
``u = (t - onset_k) / RR_k`` in [0, 1) is the beat phase.  ``beat_times_s``
lists every onset from the beat containing ``min(t_s)`` up to the onset that
ends the beat containing ``max(t_s)``, so ``np.diff(beat_times_s)`` are the RR
intervals of every beat that is shown.

The data template
-----------------
``skinrender/data/pulse_template.json`` holds a periodic sum of Gaussians in
beat phase, fitted by ``scripts/fit_pulse_template.py`` to the ensemble-averaged
beat of the 5-minute fingertip pulse-oximeter recording ``systole/datasets/ppg.npy``
shipped with Systole 0.3.1 (N. Legrand, M. Allen, "Systole: A python package
for cardiac signal synchrony and analysis", J. Open Source Softw. 7(69) (2022)
3832; 75 Hz, 253 of 368 beats kept)::

    m(phi) = c + sum_i a_i * sum_{n=-2..2} exp(-(phi - mu_i - n)^2 / (2 sigma_i^2))

with four positive waves (systolic wave, its decay, diastolic wave, diastolic
run-off); the dicrotic notch is the dip between the systolic decay and the
diastolic wave.  :func:`template` returns m normalised to zero mean and unit
std over one period.

The raw beats are blood-volume beats as recorded: their minimum is the foot and
diastole runs off monotonically (J. Allen, Physiol. Meas. 28 (2007) R1-R39;
M. Elgendi, Curr. Cardiol. Rev. 8 (2012) 14-25; Windkessel run-off, O. Frank,
Z. Biol. 37 (1899) 483-526), so no sensor correction is applied.  A pulse
oximeter's plethysmogram is also what rPPG networks are trained against (the
labels of PURE and UBFC-rPPG come from CMS50E finger oximeters).  Its 2nd
harmonic is 0.51 of the fundamental.  (An earlier template, from HeartPy's
AC-coupled example recording after undoing a guessed sensor high-pass, had
0.69, and rPPG networks read a rendered 60 BPM avatar with it at 120 BPM in
some render settings; see the script's docstring.)

Heart-rate dependence of the beat shape (``systole_scaling="bazett"``, default)
-------------------------------------------------------------------------------
When the heart rate rises, systole shortens less than diastole.  The template's
systole (foot to dicrotic notch, phase ``phi_n``, duration ``phi_n * RR_ref``
at the recording's mean interval ``RR_ref``) is scaled with Bazett's square-root
law (H. C. Bazett, "An analysis of the time-relations of electrocardiograms",
Heart 7 (1920) 353-370: duration of systole = K * sqrt(cycle length))::

    T_sys(RR) = phi_n * RR_ref * sqrt(RR / RR_ref)
    f_sys(RR) = T_sys / RR = phi_n * sqrt(RR_ref / RR)     (clipped to [0.05, 0.9])

and the beat phase u is mapped piecewise linearly onto template phase:
``phi = u * phi_n / f_sys`` for ``u < f_sys``, else
``phi = phi_n + (u - f_sys) * (1 - phi_n) / (1 - f_sys)``.  Because the notch
is a minimum of the template (zero slope), the warped beat stays smooth.
``systole_scaling="none"`` gives the plain time-normalised beat; a number
alpha in [0, 1] uses ``T_sys ~ RR**alpha`` (0.5 = Bazett, 1 = none, 0 = fixed
systole).  Bazett's exponent matches the population regression of left
ventricular ejection time, LVET = 413 - 1.7 HR ms (men; A. M. Weissler,
W. S. Harris, C. D. Schoenfeld, Circulation 37 (1968) 149-159): 311 ms at
60 BPM -> 238 ms at 103 BPM is RR**0.50.

Beat times: respiratory sinus arrhythmia and HRV
------------------------------------------------
Beat onsets follow the integral pulse frequency modulation (IPFM) model
(E. J. Bayly, IEEE Trans. Biomed. Eng. 15 (1968) 257-265; J. Mateo and
P. Laguna, IEEE Trans. Biomed. Eng. 47 (2000) 985-996): the instantaneous
rate is ``HR(t) = HR0 * (1 + d * sin(2 pi f_r t))`` (``d = rsa_depth``,
``f_r = respiration_rate_bpm / 60``; heart rate rises and falls once per
breath: respiratory sinus arrhythmia, J. A. Hirsch and B. Bishop, Am. J.
Physiol. 241 (1981) H620-H629), and beat k starts where::

    Phi(t) = (HR0 / 60) * (t + d * (1 - cos(2 pi f_r t)) / (2 pi f_r)) = k

(so the mean rate over whole breaths is exactly HR0 and, without modulation,
onsets lie at t = k * 60 / HR0).  Beat-to-beat variability then adds
independent Gaussian jitter of standard deviation ``hrv_sd_ms`` to each RR
interval (white: no LF/HF spectral shaping).  Optional respiratory amplitude
and baseline modulation (RIAV and RIIV in W. Karlen et al., IEEE Trans.
Biomed. Eng. 60 (2013) 1946-1953) use the same respiration signal
``r(t) = sin(2 pi f_r t)``::

    y(t) = s(u(t), RR_k) * (1 + resp_amplitude_depth * r(t)) + resp_baseline_depth * r(t)

before the final zero-mean, unit-std normalisation (s has unit std).
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy import signal as _signal

from skinrender.checks import positive_float, positive_int
from skinrender.errors import SkinrenderError

__all__ = [
    "HR_MIN_BPM",
    "HR_MAX_BPM",
    "DEFAULT_HEART_RATE_BPM",
    "NYQUIST_HARMONIC",
    "MAX_FRAMES",
    "MAX_RECORDING_GAP_S",
    "check_sampling",
    "check_frame_count",
    "clip_frame_count",
    "Pulse",
    "frame_times",
    "data_pulse",
    "sine_pulse",
    "recorded_pulse",
    "make_pulse",
    "template",
    "template_model",
    "template_features",
    "load_template",
    "estimate_heart_rate_bpm",
    "detect_beats",
    "read_pulse_csv",
    "TIME_COLUMNS_S",
    "TIME_COLUMNS_MS",
    "VALUE_COLUMNS",
]

#: Supported mean heart-rate range (inclusive), beats per minute: the lower end ...
HR_MIN_BPM = 40
#: ... and the upper end.
HR_MAX_BPM = 180

#: Respiration rates accepted for RSA/amplitude/baseline modulation, breaths/min.
RESP_MIN_BPM = 4.0
RESP_MAX_BPM = 60.0

#: CSV header names accepted for a user's recording (case-insensitive).
TIME_COLUMNS_S = ("t_s", "time_s", "time", "t", "seconds")
TIME_COLUMNS_MS = ("t_ms", "time_ms")
VALUE_COLUMNS = ("value", "ppg", "bvp", "pulse", "pleth", "signal")

#: A recording must cover at least this long (three beats at HR_MIN_BPM).
MIN_RECORDING_S = 3 * 60.0 / HR_MIN_BPM
#: ... and be sampled at least this fast (>= 3 samples per beat at HR_MAX_BPM).
MIN_RECORDING_RATE_HZ = 10.0
#: Longest gap between two samples of a recording: half the shortest supported beat (60 / HR_MAX_BPM / 2 s).
#: Linear interpolation across a longer gap can hide a whole systolic upstroke and invents the beats inside it.
MAX_RECORDING_GAP_S = 0.5 * 60.0 / HR_MAX_BPM
#: Band searched for a recording's own rate: from half HR_MIN_BPM to three times HR_MAX_BPM (capped at the
#: recording's Nyquist frequency), so a rate outside the supported range is found, not folded onto a harmonic
#: or subharmonic inside it (a 300 BPM recording read in the 40-180 BPM band looks like 150 BPM).
RECORDING_RATE_BAND_BPM = (0.5 * HR_MIN_BPM, 3.0 * HR_MAX_BPM)
#: Retiming a recording (``heart_rate_bpm`` given) by more than this factor either way is warned about: the
#: recording's systole is stretched with its RR interval, while Bazett's law (module docstring) has it scale with
#: the square root, so at 1.2x it is sqrt(1.2) - 1 = 9.5 % off and its variability is rescaled with it.
RETIME_WARN_FACTOR = 1.2

#: Default heart rate, BPM: a typical resting adult rate (normal resting range 60-100 BPM, American Heart
#: Association) and the rate of the README's examples.
DEFAULT_HEART_RATE_BPM = 72.0

#: The pulse harmonic that must lie below the Nyquist frequency ``fps / 2`` of the frames, with a strict
#: inequality: ``NYQUIST_HARMONIC * HR / 60 < fps / 2``.  The data template's harmonics
#: (skinrender/data/pulse_template.json) are 1 : 0.51 : 0.40 : 0.15 of the fundamental; with the 2nd below
#: Nyquist, (a) the fundamental keeps a factor-2 margin, which covers the fastest instantaneous rate of respiratory
#: sinus arrhythmia (rsa_depth < 0.5 raises the rate by less than 1.5x), and (b) the 3rd harmonic, where it
#: aliases, folds to ``fps - 3 f`` > f, above the fundamental, so the spectrum's strongest and lowest peak is still
#: the heart rate.  An aliased 2nd harmonic (0.51) can fold below the fundamental: ``--fps 4 --bpm 180`` shows
#: 60 BPM.
NYQUIST_HARMONIC = 2

#: Longest clip or frame sequence, in frames: one hour at 60 fps.  Every frame is composed (or rendered) and
#: written one at a time and listed in the ground-truth sidecar (its time and pulse values); an hour is far
#: longer than the recordings rPPG is evaluated on (UBFC-rPPG: about 1 min per subject, S. Bobbia et al.,
#: Pattern Recognit. Lett. 124 (2019) 82-90).
MAX_FRAMES = 216_000

#: The fitted template's file, package data of :mod:`skinrender.data` (written by scripts/fit_pulse_template.py).
TEMPLATE_FILE = "pulse_template.json"

_SQRT2 = math.sqrt(2.0)


# --------------------------------------------------------------------------- #
# Pulse container
# --------------------------------------------------------------------------- #
def _jsonable(obj):
    """Convert numpy scalars/arrays inside ``obj`` to plain Python (JSON-safe)."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [_jsonable(v) for v in obj.tolist()]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        raise SkinrenderError(f"pulse parameter {obj!r} is not finite and cannot be written to JSON")
    return obj


@dataclass(frozen=True, eq=False)
class Pulse:
    """A blood-volume pulse sampled at ``t_s``.

    ``value`` is unitless, systole positive, zero mean and unit std over the
    whole beats covering ``t_s`` (see the module docstring).  ``beat_times_s``
    are the beat onsets (feet).  ``kind`` is ``"data"``, ``"sine"`` or
    ``"recorded"``; ``params`` holds everything needed to reproduce it
    (JSON-safe), including ``params["peak_to_peak"]`` of the unit-std waveform.
    """

    t_s: np.ndarray
    value: np.ndarray
    heart_rate_bpm: float
    beat_times_s: np.ndarray
    kind: str
    params: dict = field(default_factory=dict)

    def __post_init__(self):
        for name in ("t_s", "value", "beat_times_s"):
            arr = np.array(getattr(self, name), dtype=np.float64)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if self.t_s.shape != self.value.shape:
            raise SkinrenderError(
                f"Pulse.t_s has shape {self.t_s.shape} but value has {self.value.shape}; they must match"
            )
        object.__setattr__(self, "heart_rate_bpm", float(self.heart_rate_bpm))
        object.__setattr__(self, "params", _jsonable(dict(self.params)))

    def to_dict(self) -> dict:
        """JSON-safe dictionary (for sidecar files); inverse of :meth:`from_dict`.

        >>> p = data_pulse(frame_times(2.0, 10.0), 60.0)
        >>> d = p.to_dict()
        >>> sorted(d)
        ['beat_times_s', 'heart_rate_bpm', 'kind', 'params', 't_s', 'value']
        >>> import json; _ = json.dumps(d)
        >>> np.allclose(Pulse.from_dict(d).value, p.value)
        True
        """
        return {
            "kind": self.kind,
            "heart_rate_bpm": self.heart_rate_bpm,
            "t_s": self.t_s.tolist(),
            "value": self.value.tolist(),
            "beat_times_s": self.beat_times_s.tolist(),
            "params": _jsonable(self.params),
        }

    @classmethod
    def from_dict(cls, d: dict) -> "Pulse":
        """Rebuild a :class:`Pulse` from :meth:`to_dict` output."""
        try:
            return cls(
                t_s=np.asarray(d["t_s"], float),
                value=np.asarray(d["value"], float),
                heart_rate_bpm=float(d["heart_rate_bpm"]),
                beat_times_s=np.asarray(d["beat_times_s"], float),
                kind=str(d["kind"]),
                params=dict(d.get("params", {})),
            )
        except KeyError as exc:
            raise SkinrenderError(f"pulse dictionary lacks the key {exc}; write it with Pulse.to_dict()") from None


# --------------------------------------------------------------------------- #
# Validation helpers
# --------------------------------------------------------------------------- #
def _check_heart_rate(heart_rate_bpm, what="heart_rate_bpm") -> float:
    try:
        hr = float(heart_rate_bpm)
    except (TypeError, ValueError):
        raise SkinrenderError(
            f"{what} must be a number of beats per minute between {HR_MIN_BPM} and {HR_MAX_BPM}, got {heart_rate_bpm!r}"
        ) from None
    if not (math.isfinite(hr) and HR_MIN_BPM <= hr <= HR_MAX_BPM):
        raise SkinrenderError(
            f"{what} = {heart_rate_bpm!r} BPM is outside the supported range {HR_MIN_BPM} to {HR_MAX_BPM} BPM; "
            f"choose a rate in that range"
        )
    return hr


def _check_times(t_s, *, strictly_increasing=False, min_len=1) -> np.ndarray:
    try:
        t = np.asarray(t_s, dtype=np.float64)
    except (TypeError, ValueError):
        raise SkinrenderError("t_s must be a 1-D array of times in seconds") from None
    if t.ndim != 1 or t.size < min_len:
        raise SkinrenderError(f"t_s must be a 1-D array of at least {min_len} time(s) in seconds, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise SkinrenderError("t_s contains NaN or infinite times; pass finite times in seconds")
    if strictly_increasing and np.any(np.diff(t) <= 0):
        raise SkinrenderError("t_s must be strictly increasing")
    return t


def _check_seed(seed):
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or int(seed) < 0:
        raise SkinrenderError(f"seed must be a non-negative integer or None, got {seed!r}")
    return int(seed)


# --------------------------------------------------------------------------- #
# Frame times
# --------------------------------------------------------------------------- #
def frame_times(duration_s: float, fps: float) -> np.ndarray:
    """Frame times ``t_i = i / fps`` for ``i = 0 .. N-1``, ``N = ceil(duration_s * fps)``
    (every frame that starts before ``duration_s``).

    >>> frame_times(1.0, 4.0).tolist()
    [0.0, 0.25, 0.5, 0.75]
    >>> frame_times(0.0, 30.0)
    Traceback (most recent call last):
    ...
    skinrender.errors.SkinrenderError: duration_s must be a finite number > 0, got 0.0
    """
    for name, v in (("duration_s", duration_s), ("fps", fps)):
        try:
            ok = math.isfinite(float(v)) and float(v) > 0
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise SkinrenderError(f"{name} must be a finite number > 0, got {v!r}")
    n = max(1, int(math.ceil(float(duration_s) * float(fps) - 1e-9)))
    check_frame_count(n, "duration_s * fps")
    return np.arange(n, dtype=np.float64) / float(fps)


def check_frame_count(n_frames, what: str = "--frames") -> int:
    """``n_frames`` as a whole number in [1, :data:`MAX_FRAMES`]; ``what`` names it in the message.

    >>> check_frame_count(300)
    300
    """
    n = positive_int(what, n_frames)
    if n > MAX_FRAMES:
        raise SkinrenderError(f"{what} gives {n} frames; at most {MAX_FRAMES} (one hour at 60 fps) are written, "
                              f"each one at a time and listed in the sidecar; make the clip shorter")
    return n


def clip_frame_count(duration_s, fps, *, duration_option: str = "--duration", fps_option: str = "--fps") -> int:
    """Frames of a still photo's clip, ``ceil(duration_s * fps)`` (as :func:`frame_times`), checked before any work:
    both finite and > 0, at most :data:`MAX_FRAMES` frames; messages name the command's options.

    >>> clip_frame_count(10, 30)
    300
    """
    d = positive_float(duration_option, duration_s)
    f = positive_float(fps_option, fps)
    n = d * f
    if n > MAX_FRAMES:
        raise SkinrenderError(
            f"{duration_option} {d:g} s at {fps_option} {f:g} makes {n:.3g} frames; at most {MAX_FRAMES} (one hour at "
            f"60 fps) are written, each listed in the sidecar; give a shorter {duration_option} or a lower {fps_option}")
    return max(1, int(math.ceil(n - 1e-9)))


def check_sampling(heart_rate_bpm, fps, *, bpm_option: str = "--bpm", fps_source: str = "--fps") -> float:
    """The one check that frames at ``fps`` can show a pulse at ``heart_rate_bpm``: the rate in
    [HR_MIN_BPM, HR_MAX_BPM] and its :data:`NYQUIST_HARMONIC`-th harmonic strictly below ``fps / 2``
    (``2 * 2 * HR / 60 < fps``); returns the rate.  ``bpm_option`` and ``fps_source`` (``"--fps"``, or
    ``"the video's rate"``) name the two numbers in the message.

    >>> check_sampling(72, 30)
    72.0
    >>> check_sampling(180, 4)
    Traceback (most recent call last):
    ...
    skinrender.errors.SkinrenderError: --bpm 180 at 4 fps (--fps) breaks the Nyquist limit: the pulse's 2nd harmonic (6 Hz, 0.51 of the fundamental in skinrender/data/pulse_template.json) must stay below fps / 2, so 180 BPM needs more than 12 fps; lower --bpm below 60 or raise the frame rate
    """
    hr = _check_heart_rate(heart_rate_bpm, bpm_option)
    rate = positive_float(fps_source, fps)
    f_h = NYQUIST_HARMONIC * hr / 60.0
    if not f_h < rate / 2.0:
        raise SkinrenderError(
            f"{bpm_option} {hr:g} at {rate:g} fps ({fps_source}) breaks the Nyquist limit: the pulse's 2nd harmonic "
            f"({f_h:.3g} Hz, 0.51 of the fundamental in skinrender/data/pulse_template.json) must stay below fps / 2, "
            f"so {hr:g} BPM needs more than {2.0 * f_h:.3g} fps; lower {bpm_option} below "
            f"{60.0 * rate / (2.0 * NYQUIST_HARMONIC):.3g} or raise the frame rate")
    return hr


# --------------------------------------------------------------------------- #
# Template
# --------------------------------------------------------------------------- #
def template_model(phase, offset: float, components) -> np.ndarray:
    """Periodic sum of Gaussians in beat phase (unnormalised)::

        m(phi) = offset + sum_i a_i * sum_{n=-2..2} exp(-(phi - mu_i - n)^2 / (2 sigma_i^2))

    ``components`` is a sequence of ``(a_i, mu_i, sigma_i)``; ``phi`` is reduced
    modulo 1.  With ``sigma_i <= 0.2`` the images ``|n| >= 3`` are below e^-50,
    so m is periodic with period 1 to machine precision.

    >>> float(template_model(0.25, 0.0, [(1.0, 0.25, 0.1)]).round(6))
    1.0
    """
    phi = np.mod(np.asarray(phase, dtype=np.float64), 1.0)
    comps = np.asarray(components, dtype=np.float64).reshape(-1, 3)
    out = np.full(phi.shape, float(offset))
    for a, mu, sigma in comps:
        for n in (-2, -1, 0, 1, 2):
            out = out + a * np.exp(-((phi - mu - n) ** 2) / (2.0 * sigma * sigma))
    return out


@lru_cache(maxsize=1)
def _template_cached():
    from skinrender.data import data_path

    try:
        text = data_path(TEMPLATE_FILE).read_text(encoding="utf-8")
    except OSError as exc:
        raise SkinrenderError(
            f"cannot read the pulse template {TEMPLATE_FILE} ({exc}); reinstall skinrender or run "
            f"scripts/fit_pulse_template.py"
        ) from None
    data = json.loads(text)
    sha = hashlib.sha256(text.encode("utf-8")).hexdigest()
    coef = data["coefficients"]
    offset = float(coef["offset"])
    comps = tuple((float(c["amplitude"]), float(c["center_phase"]), float(c["width_phase"])) for c in coef["components"])
    grid = (np.arange(8192) + 0.5) / 8192
    m = template_model(grid, offset, comps)
    mean, std = float(m.mean()), float(m.std())
    return data, sha, offset, comps, mean, std


def load_template() -> dict:
    """The committed template JSON (coefficients, features, provenance), as a new dict."""
    return json.loads(json.dumps(_template_cached()[0]))


def template(phase) -> np.ndarray:
    """Fitted beat shape over phase in [0, 1) (values outside are wrapped),
    normalised to zero mean and unit std over one period; systole positive,
    phase 0 = beat onset (foot).

    >>> phi = (np.arange(1000) + 0.5) / 1000
    >>> s = template(phi)
    >>> round(float(s.mean()), 6) == 0.0, round(float(s.std()), 6)
    (True, 1.0)
    >>> 0.05 < float(phi[np.argmax(s)]) < 0.25        # systolic peak early in the beat
    True
    """
    _, _, offset, comps, mean, std = _template_cached()
    return (template_model(phase, offset, comps) - mean) / std


def template_features() -> dict:
    """Phases and normalised values of the template's systolic peak, dicrotic
    notch (local minimum) and diastolic peak, plus the reference interval.

    >>> f = template_features()
    >>> f["systolic_peak_phase"] < f["notch_phase"] < f["diastolic_peak_phase"]
    True
    >>> f["systolic_peak_value"] > f["diastolic_peak_value"] > f["notch_value"]
    True
    """
    data = _template_cached()[0]
    phi = (np.arange(20000) + 0.5) / 20000
    s = template(phi)
    i_sys = int(np.argmax(s))
    # first local minimum after the systolic peak, then first local maximum after it
    ds = np.diff(s)
    after = np.arange(i_sys, len(s) - 2)
    i_notch = int(next(i + 1 for i in after if ds[i] < 0 <= ds[i + 1]))
    i_dia = int(next(i + 1 for i in range(i_notch, len(s) - 2) if ds[i] > 0 >= ds[i + 1]))
    return {
        "systolic_peak_phase": float(phi[i_sys]),
        "systolic_peak_value": float(s[i_sys]),
        "notch_phase": float(phi[i_notch]),
        "notch_value": float(s[i_notch]),
        "diastolic_peak_phase": float(phi[i_dia]),
        "diastolic_peak_value": float(s[i_dia]),
        "peak_to_peak": float(s.max() - s.min()),
        "reference_rr_s": float(data["reference"]["rr_s"]),
    }


@lru_cache(maxsize=1)
def _notch_and_ref():
    f = template_features()
    return f["notch_phase"], f["reference_rr_s"]


def _systole_exponent(scaling) -> float:
    """``"bazett"`` -> 0.5, ``"none"`` -> 1.0, or a number alpha in [0, 1] (T_sys proportional to RR**alpha)."""
    if isinstance(scaling, str):
        if scaling == "bazett":
            return 0.5
        if scaling == "none":
            return 1.0
    elif isinstance(scaling, (int, float, np.floating)) and not isinstance(scaling, bool):
        if math.isfinite(float(scaling)) and 0.0 <= float(scaling) <= 1.0:
            return float(scaling)
    raise SkinrenderError(
        f"systole_scaling must be 'bazett', 'none' or an exponent alpha in [0, 1] (T_sys ~ RR**alpha), got {scaling!r}"
    )


def _systolic_fraction(rr_s, scaling):
    """f_sys(RR) = phi_n * (RR_ref / RR)**(1 - alpha), clipped to [0.05, 0.9]; alpha = 0.5 is Bazett (1920)."""
    phi_n, rr_ref = _notch_and_ref()
    alpha = _systole_exponent(scaling)
    rr = np.asarray(rr_s, dtype=np.float64)
    if alpha == 1.0:
        return np.full(rr.shape, phi_n)
    return np.clip(phi_n * (rr_ref / rr) ** (1.0 - alpha), 0.05, 0.9)


def _data_shape(u, rr_s, scaling: str):
    """Template value at beat phase u of a beat lasting rr_s (see module docstring)."""
    phi_n, _ = _notch_and_ref()
    f = _systolic_fraction(rr_s, scaling)
    u = np.asarray(u, dtype=np.float64)
    phi = np.where(u < f, u * (phi_n / f), phi_n + (u - f) * ((1.0 - phi_n) / (1.0 - f)))
    return template(phi)


def _fundamental_peak_phase(rr_s: float, scaling: str) -> float:
    """Beat phase where the first harmonic of the data beat peaks: with
    c1 = mean_j s(u_j) exp(-2 pi i u_j), s ~ 2|c1| cos(2 pi (u - u1)), u1 = -arg(c1)/(2 pi)."""
    u = (np.arange(2048) + 0.5) / 2048
    s = _data_shape(u, np.full(u.shape, rr_s), scaling)
    c1 = np.mean(s * np.exp(-2j * np.pi * u))
    return float(np.mod(-np.angle(c1) / (2 * np.pi), 1.0))


# --------------------------------------------------------------------------- #
# Beat times (IPFM with RSA, plus white RR jitter)
# --------------------------------------------------------------------------- #
def _ipfm_phase(t, hr, f_r, d):
    t = np.asarray(t, dtype=np.float64)
    if d == 0.0:
        return t * hr / 60.0
    w = 2 * np.pi * f_r
    return (hr / 60.0) * (t + d * (1.0 - np.cos(w * t)) / w)


def _ipfm_onset(k, hr, f_r, d):
    """Solve Phi(t) = k (Newton; Phi is strictly increasing since |d| < 1)."""
    k = np.asarray(k, dtype=np.float64)
    t = k * 60.0 / hr
    if d == 0.0:
        return t
    w = 2 * np.pi * f_r
    for _ in range(60):
        g = _ipfm_phase(t, hr, f_r, d) - k
        dg = (hr / 60.0) * (1.0 + d * np.sin(w * t))
        step = g / dg
        t = t - step
        if np.max(np.abs(step)) < 1e-13:
            break
    return t


def _beat_onsets(t_min, t_max, hr, hrv_sd_ms, resp_bpm, rsa_depth, seed):
    f_r = 0.0 if resp_bpm is None else resp_bpm / 60.0
    d = float(rsa_depth) if resp_bpm is not None else 0.0
    rr0 = 60.0 / hr
    k0 = math.floor(float(_ipfm_phase(t_min, hr, f_r, d)) + 1e-12)
    n = int(math.ceil((t_max - t_min) / rr0 * (1.0 + abs(d)) * 1.2)) + 4
    sd_s = hrv_sd_ms / 1000.0
    while True:
        ks = np.arange(k0, k0 + n + 1)
        onsets = _ipfm_onset(ks, hr, f_r, d)
        if sd_s > 0:
            rng = np.random.default_rng(seed)
            rr = np.diff(onsets) + sd_s * rng.standard_normal(n)
            rr = np.maximum(rr, 0.3 * rr0)
            onsets = onsets[0] + np.concatenate(([0.0], np.cumsum(rr)))
        # the beat containing t_min must start at or before it
        if onsets[0] > t_min:  # pragma: no cover - guarded by k0 = floor(Phi(t_min))
            onsets = np.concatenate(([onsets[0] - rr0],  onsets))
        if onsets[-1] > t_max:
            last = int(np.argmax(onsets > t_max))
            first = int(np.searchsorted(onsets, t_min, side="right")) - 1
            return onsets[max(first, 0): last + 1]
        n *= 2


# --------------------------------------------------------------------------- #
# Synthesis
# --------------------------------------------------------------------------- #
def _validate_modulation(hr, hrv_sd_ms, respiration_rate_bpm, rsa_depth, amp_depth, base_depth):
    try:
        hrv = float(hrv_sd_ms)
    except (TypeError, ValueError):
        raise SkinrenderError(f"hrv_sd_ms must be a number of milliseconds >= 0, got {hrv_sd_ms!r}") from None
    max_hrv = 250.0 * 60.0 / hr  # 25 % of the mean RR interval, in ms
    if not (math.isfinite(hrv) and 0.0 <= hrv <= max_hrv):
        raise SkinrenderError(
            f"hrv_sd_ms = {hrv_sd_ms!r} must be between 0 and {max_hrv:.0f} ms (25 % of the mean RR interval "
            f"at {hr:g} BPM)"
        )
    vals = {}
    for name, v, lo, hi in (
        ("rsa_depth", rsa_depth, 0.0, 0.5),
        ("resp_amplitude_depth", amp_depth, -0.95, 0.95),
        ("resp_baseline_depth", base_depth, -5.0, 5.0),
    ):
        try:
            fv = float(v)
        except (TypeError, ValueError):
            raise SkinrenderError(f"{name} must be a number, got {v!r}") from None
        if not (math.isfinite(fv) and lo <= fv <= hi) or (name == "rsa_depth" and fv >= hi):
            raise SkinrenderError(f"{name} = {v!r} is outside the allowed range [{lo}, {hi}{')' if name == 'rsa_depth' else ']'}")
        vals[name] = fv
    resp = None
    if respiration_rate_bpm is not None:
        try:
            resp = float(respiration_rate_bpm)
        except (TypeError, ValueError):
            raise SkinrenderError(f"respiration_rate_bpm must be breaths per minute, got {respiration_rate_bpm!r}") from None
        if not (math.isfinite(resp) and RESP_MIN_BPM <= resp <= RESP_MAX_BPM):
            raise SkinrenderError(
                f"respiration_rate_bpm = {respiration_rate_bpm!r} is outside {RESP_MIN_BPM:g} to {RESP_MAX_BPM:g} "
                f"breaths per minute"
            )
        if resp >= hr / 2.0:
            raise SkinrenderError(
                f"respiration_rate_bpm = {resp:g} must be below half the heart rate ({hr / 2:g}): beats sample the "
                f"respiratory modulation"
            )
    elif any(vals[k] != 0.0 for k in vals):
        raise SkinrenderError(
            "rsa_depth / resp_amplitude_depth / resp_baseline_depth need respiration_rate_bpm (breaths per minute)"
        )
    return hrv, resp, vals["rsa_depth"], vals["resp_amplitude_depth"], vals["resp_baseline_depth"]


def _onsets_for(t_min, t_max, hr, hrv, resp, rsa, seed, beat_times_s):
    """Beat onsets covering ``[t_min, t_max]``: the given ``beat_times_s`` (checked), else IPFM + jitter
    (:func:`_beat_onsets`); and the seed used (a fresh one is drawn for HRV without ``seed``)."""
    if beat_times_s is not None:
        onsets = _check_times(beat_times_s, strictly_increasing=True, min_len=2)
        if onsets[0] > t_min or onsets[-1] <= t_max:
            raise SkinrenderError(
                "beat_times_s must start at or before min(t_s) and end after max(t_s) (pass Pulse.beat_times_s "
                "of a pulse computed for the same times)"
            )
        return onsets, seed
    if hrv > 0 and seed is None:
        seed = int(np.random.SeedSequence().generate_state(1)[0])
    return _beat_onsets(t_min, t_max, hr, hrv, resp, rsa, seed), seed


def _beat_shape(kind: str, hr: float, systole_scaling):
    """``(shape(u, rr_k), phase_offset)``: the beat shape at phase ``u`` of a beat lasting ``rr_k`` -- the
    data template (:func:`_data_shape`), or for the sine ``sqrt(2) cos(2 pi (u - u1))`` with ``u1`` where the
    data beat's first harmonic peaks (:func:`_fundamental_peak_phase`; ``phase_offset`` = ``u1``, None for data)."""
    if kind == "data":
        return (lambda u, rr_k: _data_shape(u, rr_k, systole_scaling)), None
    phase_offset = _fundamental_peak_phase(60.0 / hr, "bazett")
    return (lambda u, rr_k: _SQRT2 * np.cos(2 * np.pi * (u - phase_offset))), phase_offset


def _kind_params(kind: str, systole_scaling, alpha: float, phase_offset) -> dict:
    """The waveform-specific part of :attr:`Pulse.params`: the template's provenance, or the sine's phase."""
    if kind != "data":
        return {"phase_offset": phase_offset,
                "phase_offset_note": "sine peaks where the data beat's first harmonic peaks"}
    tpl, sha = _template_cached()[:2]
    return {"systole_scaling": systole_scaling, "systole_exponent": alpha,
            "template": {"file": "skinrender/data/pulse_template.json", "sha256": sha,
                         "source_file": tpl["provenance"]["source_file"]}}


def _synthesize(kind, t_s, heart_rate_bpm, hrv_sd_ms, respiration_rate_bpm, rsa_depth, seed,
                resp_amplitude_depth, resp_baseline_depth, systole_scaling, beat_times_s):
    """The body of :func:`data_pulse` and :func:`sine_pulse` (``kind`` = ``"data"`` or ``"sine"``): beat
    onsets, the beat shape in beat phase with respiratory modulation (module docstring), normalised to zero
    mean and unit std over the whole beats on a dense midpoint grid."""
    hr = _check_heart_rate(heart_rate_bpm)
    t = _check_times(t_s)
    alpha = _systole_exponent(systole_scaling)
    hrv, resp, rsa, amp_d, base_d = _validate_modulation(
        hr, hrv_sd_ms, respiration_rate_bpm, rsa_depth, resp_amplitude_depth, resp_baseline_depth
    )
    onsets, seed_used = _onsets_for(float(t.min()), float(t.max()), hr, hrv, resp, rsa, _check_seed(seed),
                                    beat_times_s)
    rr = np.diff(onsets)
    f_r = 0.0 if resp is None else resp / 60.0
    shape, phase_offset = _beat_shape(kind, hr, systole_scaling)

    def evaluate(tt):
        k = np.clip(np.searchsorted(onsets, tt, side="right") - 1, 0, len(rr) - 1)
        u = np.clip((tt - onsets[k]) / rr[k], 0.0, 1.0)
        y = shape(u, rr[k])
        if f_r > 0 and (amp_d != 0.0 or base_d != 0.0):
            r = np.sin(2 * np.pi * f_r * tt)
            y = y * (1.0 + amp_d * r) + base_d * r
        return y

    # normalisation over the whole beats covering t_s, on a dense midpoint grid
    span = onsets[-1] - onsets[0]
    n_dense = int(min(max(256 * len(rr), 256 * span / rr.min()), 4_000_000))
    dense = onsets[0] + (np.arange(n_dense) + 0.5) * (span / n_dense)
    yd = evaluate(dense)
    mean, std = float(yd.mean()), float(yd.std())
    value = (evaluate(t) - mean) / std
    params = {
        "waveform": kind,
        "heart_rate_bpm": hr,
        "hrv_sd_ms": hrv,
        "respiration_rate_bpm": resp,
        "rsa_depth": rsa,
        "resp_amplitude_depth": amp_d,
        "resp_baseline_depth": base_d,
        "seed": seed_used,
        "beat_times_given": beat_times_s is not None,
        "n_beats": int(len(rr)),
        "rr_mean_s": float(rr.mean()),
        "rr_sd_ms": float(rr.std(ddof=1) * 1000.0) if len(rr) > 1 else 0.0,
        "peak_to_peak": float((yd.max() - yd.min()) / std),
        "normalisation": {"mean": mean, "std": std, "over_s": [float(onsets[0]), float(onsets[-1])]},
        "sign_convention": "blood-volume pulse, systole positive, zero mean, unit std over whole beats",
        **_kind_params(kind, systole_scaling, alpha, phase_offset),
    }
    return Pulse(t_s=t, value=value, heart_rate_bpm=hr, beat_times_s=onsets, kind=kind, params=params)


def data_pulse(t_s, heart_rate_bpm, *, hrv_sd_ms=0.0, respiration_rate_bpm=None, rsa_depth=0.0, seed=None,
               resp_amplitude_depth=0.0, resp_baseline_depth=0.0, systole_scaling="bazett",
               beat_times_s=None) -> Pulse:
    """Data-derived blood-volume pulse at ``heart_rate_bpm`` (40..180) sampled at ``t_s``.

    Each beat is the fitted template (systolic peak, dicrotic notch, diastolic
    peak), with Bazett-scaled systole (``systole_scaling="bazett"``) or plainly
    time-normalised (``"none"``).  ``hrv_sd_ms``: SD of the white RR jitter;
    ``respiration_rate_bpm`` and ``rsa_depth`` (peak fractional heart-rate
    swing): IPFM respiratory sinus arrhythmia; ``resp_amplitude_depth`` /
    ``resp_baseline_depth``: respiratory amplitude / baseline modulation (see
    the module docstring for the formulas).  ``seed`` (int) makes the HRV
    reproducible (``numpy.random.default_rng(seed)``); with ``seed=None`` and
    HRV a fresh seed is drawn and recorded in ``params["seed"]``.
    ``beat_times_s`` imposes given beat onsets (e.g. another pulse's).
    Returns values with zero mean and unit std over whole beats.

    >>> p = data_pulse(frame_times(10.0, 30.0), 72.0)
    >>> round(float(np.std(p.value)), 1), p.kind
    (1.0, 'data')
    >>> abs(estimate_heart_rate_bpm(p.t_s, p.value) - 72.0) < 1.0
    True
    >>> data_pulse([0.0, 1.0], 200.0)
    Traceback (most recent call last):
    ...
    skinrender.errors.SkinrenderError: heart_rate_bpm = 200.0 BPM is outside the supported range 40 to 180 BPM; choose a rate in that range
    """
    return _synthesize("data", t_s, heart_rate_bpm, hrv_sd_ms, respiration_rate_bpm, rsa_depth, seed,
                       resp_amplitude_depth, resp_baseline_depth, systole_scaling, beat_times_s)


def sine_pulse(t_s, heart_rate_bpm, *, hrv_sd_ms=0.0, respiration_rate_bpm=None, rsa_depth=0.0, seed=None,
               resp_amplitude_depth=0.0, resp_baseline_depth=0.0, beat_times_s=None) -> Pulse:
    """Baseline: a sine matched to :func:`data_pulse` in frequency and RMS amplitude.

    Within beat k: ``s(u) = sqrt(2) * cos(2 pi (u - u1))`` with ``u`` the beat
    phase and ``u1`` the phase where the data beat's first harmonic peaks (so
    the sine is aligned with the data waveform).  The same arguments and seed
    give the same beat times as :func:`data_pulse` (same HRV/RSA), so the sine
    follows the same instantaneous phase; ``beat_times_s`` imposes given onsets.
    Zero mean, unit std over whole beats; peak-to-peak 2*sqrt(2) at constant
    rate.

    >>> s = sine_pulse(frame_times(10.0, 30.0), 72.0)
    >>> round(s.params["peak_to_peak"], 3)
    2.828
    """
    return _synthesize("sine", t_s, heart_rate_bpm, hrv_sd_ms, respiration_rate_bpm, rsa_depth, seed,
                       resp_amplitude_depth, resp_baseline_depth, "bazett", beat_times_s)


# --------------------------------------------------------------------------- #
# Analysis: rate estimate and beat detection
# --------------------------------------------------------------------------- #
def _uniform(t, x, fs=None):
    """Resample (t, x) onto a uniform grid at fs (default 1 / median dt)."""
    dt = np.diff(t)
    if fs is None:
        fs = 1.0 / float(np.median(dt))
    if np.allclose(dt, 1.0 / fs, rtol=1e-6, atol=0):
        return t.copy(), x.copy(), fs
    n = int(math.floor((t[-1] - t[0]) * fs)) + 1
    tu = t[0] + np.arange(n) / fs
    return tu, np.interp(tu, t, x), fs


#: Subharmonic-summation weights: harmonic h counts 0.84**(h-1) (D. J. Hermes, "Measurement of pitch by
#: subharmonic summation", J. Acoust. Soc. Am. 83 (1988) 257-264).
_SHS_WEIGHT = 0.84
_SHS_HARMONICS = 5


def estimate_heart_rate_bpm(t_s, value, *, band_bpm=None) -> float:
    """Dominant pulse rate (BPM): spectral peak of the fundamental, found by
    subharmonic summation over the candidates in ``band_bpm`` (default
    ``[0.9 * HR_MIN_BPM, 1.1 * HR_MAX_BPM]``; :data:`RECORDING_RATE_BAND_BPM` for a recording's own rate).

    The signal is resampled to a uniform grid (when needed), linearly
    detrended, Hann-windowed and zero-padded to a bin spacing <= 0.02 BPM,
    giving the amplitude spectrum A(f).  A pulse waveform can carry more power
    in its 2nd or 3rd harmonic than in its fundamental (a high-passed sensor
    recording often does), so candidates f in the band are
    scored by Hermes' (1988) subharmonic sum::

        S(f) = sum_{h=1..H} 0.84^(h-1) * A(h f),   H = min(5, f_Nyquist / f_max)

    (for a periodic signal S is larger at the fundamental than at any of its
    sub- or super-multiples).  The largest S picks the fundamental; its
    frequency is the local maximum of A nearest to it, refined by a parabola
    through the log-power of three bins.  A pure sine gives its frequency.

    >>> t = frame_times(20.0, 30.0)
    >>> round(estimate_heart_rate_bpm(t, np.sin(2 * np.pi * 1.25 * t)), 2)
    75.0
    """
    t = _check_times(t_s, strictly_increasing=True, min_len=8)
    x = np.asarray(value, dtype=np.float64)
    if x.shape != t.shape or not np.all(np.isfinite(x)):
        raise SkinrenderError("value must be a finite array with the same shape as t_s")
    lo_bpm, hi_bpm = (0.9 * HR_MIN_BPM, 1.1 * HR_MAX_BPM) if band_bpm is None else (float(band_bpm[0]),
                                                                                        float(band_bpm[1]))
    t, x, fs = _uniform(t, x)
    if t[-1] - t[0] < 60.0 / HR_MIN_BPM:
        raise SkinrenderError(
            f"need at least {60.0 / HR_MIN_BPM:g} s of signal to estimate a heart rate, got {t[-1] - t[0]:.3g} s"
        )
    x = _signal.detrend(x) * np.hanning(len(x))
    n_fft = 1 << int(math.ceil(math.log2(max(len(x) * 8, fs * 60.0 / 0.02))))
    n_fft = min(n_fft, 1 << 22)
    amp = np.abs(np.fft.rfft(x, n_fft))
    df_bpm = fs * 60.0 / n_fft
    f_bpm = np.arange(amp.size) * df_bpm
    f_hi = min(hi_bpm, 30.0 * fs)
    band = np.flatnonzero((f_bpm >= lo_bpm) & (f_bpm <= f_hi))
    if band.size < 3:
        raise SkinrenderError(f"sampling rate {fs:.3g} Hz is too low to estimate heart rates up to {hi_bpm:g} BPM")
    if amp[band].max() <= 0:
        raise SkinrenderError("the signal is constant; no heart rate can be estimated")
    n_harm = int(max(1, min(_SHS_HARMONICS, (30.0 * fs) // f_hi)))
    score = np.zeros(band.size)
    for h in range(1, n_harm + 1):
        score += _SHS_WEIGHT ** (h - 1) * amp[np.minimum(band * h, amp.size - 1)]
    i = int(band[int(np.argmax(score))])
    # climb to the local maximum of the plain spectrum (the SHS maximum can sit a bin off it)
    while 0 < i < amp.size - 1 and amp[i + 1] > amp[i]:
        i += 1
    while 0 < i < amp.size - 1 and amp[i - 1] > amp[i]:
        i -= 1
    off = 0.0
    if 0 < i < amp.size - 1 and min(amp[i - 1], amp[i + 1]) > 0:
        a, b, c = 2.0 * np.log(amp[i - 1: i + 2])
        den = a - 2 * b + c
        off = float(np.clip(0.5 * (a - c) / den, -0.5, 0.5)) if den < 0 else 0.0
    return float(f_bpm[i] + off * df_bpm)


def detect_beats(t_s, value, *, heart_rate_bpm=None, peak_indices=None):
    """Beat onsets (feet) and systolic peak times of a uniformly sampled pulse
    (systole positive).

    Peaks: ``scipy.signal.find_peaks`` on the low-passed (8 Hz, zero-phase
    Butterworth) signal with a minimum spacing of 0.6 mean beat periods
    (``heart_rate_bpm``, estimated by :func:`estimate_heart_rate_bpm` if not
    given), unless ``peak_indices`` (sample indices, e.g. from
    ``heartpy.process``) are passed.  Foot: the local minimum reached by
    walking back from the steepest upstroke point before each peak (the
    "minimum before maximum slope" foot of Y.-C. Chiu et al., Am. Heart J. 121
    (1991) 1460-1470), refined to sub-sample time by a parabola.

    Returns ``(onsets_s, peaks_s)``; onsets closer than 0.4 periods to the
    previous one are dropped.
    """
    t = _check_times(t_s, strictly_increasing=True, min_len=8)
    x = np.asarray(value, dtype=np.float64)
    dt = np.diff(t)
    fs = 1.0 / float(np.median(dt))
    if not np.allclose(dt, 1.0 / fs, rtol=1e-3):
        raise SkinrenderError("detect_beats needs uniformly sampled times")
    hr = estimate_heart_rate_bpm(t, x) if heart_rate_bpm is None else float(heart_rate_bpm)
    period_n = fs * 60.0 / hr
    xs = x
    if fs > 20.0 and len(x) > 30:
        sos = _signal.butter(4, 8.0, btype="low", fs=fs, output="sos")
        xs = _signal.sosfiltfilt(sos, x)
    if peak_indices is None:
        peaks, _ = _signal.find_peaks(xs, distance=max(1, int(0.6 * period_n)), prominence=0.3 * float(np.std(xs)))
    else:
        peaks = np.asarray(peak_indices, dtype=int)
    slope = np.diff(xs)
    onsets, peak_t = [], []
    for p in peaks:
        lo = max(1, int(p - 0.35 * period_n))
        if p - lo < 2 or p >= len(xs) - 1:
            continue
        i = lo + int(np.argmax(slope[lo:p]))
        floor = max(1, int(p - 0.7 * period_n))
        while i > floor and xs[i - 1] < xs[i]:
            i -= 1
        if i <= 1 or i >= len(xs) - 1:
            continue
        y0, y1, y2 = xs[i - 1], xs[i], xs[i + 1]
        den = y0 - 2 * y1 + y2
        off = 0.5 * (y0 - y2) / den if den > 0 else 0.0
        onsets.append(t[0] + (i + float(np.clip(off, -0.5, 0.5))) / fs)
        peak_t.append(t[p])
    onsets = np.asarray(onsets)
    peak_t = np.asarray(peak_t)
    if onsets.size:
        keep = np.concatenate(([True], np.diff(onsets) > 0.4 * period_n / fs))
        onsets, peak_t = onsets[keep], peak_t[keep]
    return onsets, peak_t


# --------------------------------------------------------------------------- #
# Recordings
# --------------------------------------------------------------------------- #
_ACCEPTED_COLUMNS = (f"time column one of {TIME_COLUMNS_S} (seconds) or {TIME_COLUMNS_MS} (milliseconds), "
                     f"value column one of {VALUE_COLUMNS}")


#: Largest recording CSV (bytes): an hour at 1 kHz with 20-byte rows is 72 MB.
MAX_RECORDING_BYTES = 128 << 20


def _row_text(row: list[str], limit: int = 80) -> str:
    """A row for a message, shortened to about ``limit`` characters."""
    r = repr(row)
    return r if len(r) <= limit else r[: limit - 5] + " ...]"


def _csv_table(path: Path) -> tuple[list[int], list[list[str]]]:
    """Line numbers and rows of a recording's CSV, comments (``#``) and blank lines skipped; the delimiter is
    ``,``, else ``;`` or tab when the header line uses it. At most :data:`MAX_RECORDING_BYTES`."""
    try:
        if path.stat().st_size > MAX_RECORDING_BYTES:
            raise SkinrenderError(f"pulse recording {str(path)!r} is larger than {MAX_RECORDING_BYTES >> 20} MiB; "
                                  "give a CSV of time and value, resampled or cut to the part you need")
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise SkinrenderError(f"cannot read pulse recording {str(path)!r}: {exc}") from None
    lines = [(n, ln) for n, ln in enumerate(text.splitlines(), start=1) if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise SkinrenderError(f"pulse recording {str(path)!r} is empty; expected a header row with {_ACCEPTED_COLUMNS}")
    header_line = lines[0][1]
    delim = ","
    if "," not in header_line:
        delim = ";" if ";" in header_line else ("\t" if "\t" in header_line else ",")
    reader = csv.reader([ln for _, ln in lines], delimiter=delim)
    try:
        return [n for n, _ in lines], list(reader)
    except csv.Error as exc:                 # a field over csv's limit (128 kB), ...
        raise SkinrenderError(f"pulse recording {str(path)!r}, line {lines[reader.line_num - 1][0]}: {exc}; fix "
                              "the line") from None


def _csv_columns(path: Path, header_row: list[str]) -> tuple[int, float, int]:
    """``(time column, its scale to seconds, value column)`` from the header (case-insensitive)."""
    header = [h.strip().lower() for h in header_row]

    def find(names):
        return next((header.index(name) for name in names if name in header), None)

    i_t, scale = find(TIME_COLUMNS_S), 1.0
    if i_t is None:
        i_t, scale = find(TIME_COLUMNS_MS), 1e-3
    i_v = find(VALUE_COLUMNS)
    if i_t is None or i_v is None:
        missing = "time" if i_t is None else "value"
        raise SkinrenderError(
            f"pulse recording {str(path)!r}: no {missing} column in header {header_row}; expected {_ACCEPTED_COLUMNS}"
        )
    return i_t, scale, i_v


def _check_recording(path: Path, t: np.ndarray, v: np.ndarray) -> None:
    """Length, time order, duration (``MIN_RECORDING_S``), rate (``MIN_RECORDING_RATE_HZ``) and a varying value."""
    if t.size < 2:
        raise SkinrenderError(f"pulse recording {str(path)!r} is too short: {t.size} sample(s); "
                              f"need at least {MIN_RECORDING_S:g} s")
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        raise SkinrenderError(
            f"pulse recording {str(path)!r}: time is not strictly increasing (at t = {t[bad[0] + 1]:g} s after "
            f"{t[bad[0]]:g} s); sort the rows and remove duplicate times"
        )
    steps = np.diff(t)
    i_gap = int(np.argmax(steps))
    if steps[i_gap] > MAX_RECORDING_GAP_S:
        raise SkinrenderError(
            f"pulse recording {str(path)!r} has a gap of {steps[i_gap]:.3g} s after t = {t[i_gap]:g} s; gaps longer "
            f"than {MAX_RECORDING_GAP_S:.3g} s (half a beat at {HR_MAX_BPM} BPM) would be filled with invented beats: "
            f"use the part before or after the gap"
        )
    duration = float(t[-1] - t[0])
    if duration < MIN_RECORDING_S:
        raise SkinrenderError(
            f"pulse recording {str(path)!r} is too short: {duration:.3g} s; need at least {MIN_RECORDING_S:g} s "
            f"(three beats at {HR_MIN_BPM} BPM)"
        )
    rate = 1.0 / float(np.median(np.diff(t)))
    if rate < MIN_RECORDING_RATE_HZ:
        raise SkinrenderError(
            f"pulse recording {str(path)!r} is sampled at {rate:.3g} Hz; need at least {MIN_RECORDING_RATE_HZ:g} Hz"
        )
    if float(np.std(v)) == 0.0:
        raise SkinrenderError(f"pulse recording {str(path)!r} has a constant value column; no pulse to use")


def read_pulse_csv(csv_path):
    """Read a pulse recording: CSV with a header row; returns ``(t_s, value)``.

    Accepted headers (case-insensitive, surrounding spaces ignored): time in
    seconds ``t_s``, ``time_s``, ``time``, ``t``, ``seconds``; or in
    milliseconds ``t_ms``, ``time_ms``; value ``value``, ``ppg``, ``bvp``,
    ``pulse``, ``pleth``, ``signal``.  Other columns are ignored; lines starting
    with ``#`` and blank lines are skipped; the delimiter is ``,`` (or ``;`` /
    tab when the header uses it).  Times must be strictly increasing, values
    finite, the recording at least MIN_RECORDING_S = 4.5 s long and sampled at
    >= 10 Hz.  Anything else raises :class:`SkinrenderError`.
    """
    path = Path(os.fspath(csv_path))
    if not path.is_file():
        raise SkinrenderError(f"pulse recording {str(path)!r} not found; pass the path of a CSV file")
    line_numbers, rows = _csv_table(path)
    i_t, scale, i_v = _csv_columns(path, rows[0])
    t_list, v_list = [], []
    for line_no, row in zip(line_numbers[1:], rows[1:]):
        if len(row) <= max(i_t, i_v):
            raise SkinrenderError(f"pulse recording {str(path)!r}, line {line_no}: too few columns in "
                                  f"{_row_text(row)}")
        try:
            tv, vv = float(row[i_t]), float(row[i_v])
        except ValueError:
            raise SkinrenderError(
                f"pulse recording {str(path)!r}, line {line_no}: non-numeric entry in {_row_text(row)}; time and "
                "value must be numbers"
            ) from None
        if not (math.isfinite(tv) and math.isfinite(vv)):
            raise SkinrenderError(f"pulse recording {str(path)!r}, line {line_no}: NaN or infinite entry in "
                                  f"{_row_text(row)}")
        t_list.append(tv * scale)
        v_list.append(vv)
    t = np.asarray(t_list)
    v = np.asarray(v_list)
    _check_recording(path, t, v)
    return t, v


def _loop_segment(tu, xu, fs, seg_start, length):
    """The whole beats ``[seg_start, seg_start + length]`` of a uniformly sampled recording on a grid of
    ``round(length fs)`` steps, less the straight line through its ends (so it loops seamlessly), normalised
    to zero mean and unit std over one loop: ``(tau_grid, y, mean, std)``."""
    n_seg = int(round(length * fs))
    tau_grid = seg_start + np.arange(n_seg + 1) * (length / n_seg)
    y = np.interp(tau_grid, tu, xu)
    y = y - (y[0] + (y[-1] - y[0]) * (tau_grid - seg_start) / length)
    body = y[:-1]  # one sample per grid step over whole beats (the last equals the first)
    mean, std = float(body.mean()), float(body.std())
    return tau_grid, (y - mean) / std, mean, std


def _looped_onsets(rel_onsets_s, length_s, scale, t):
    """Beat onsets in frame time of a loop of ``length_s`` recording seconds played ``scale`` times faster,
    repeated over the periods that cover ``t``: from the beat containing ``min(t)`` to the onset after
    ``max(t)``.  ``rel_onsets_s`` are the loop's onsets from its start, in recording seconds."""
    rel = rel_onsets_s / scale
    period = length_s / scale
    j0 = math.floor(float(t.min()) / period) - 1
    j1 = math.floor(float(t.max()) / period) + 1
    all_on = np.concatenate([rel + j * period for j in range(j0, j1 + 1)])
    first = int(np.searchsorted(all_on, t.min(), side="right")) - 1
    last = int(np.argmax(all_on > t.max()))
    return all_on[first: last + 1]


def _recording_rate(csv_path, tu: np.ndarray, xu: np.ndarray) -> float:
    """The recording's own rate, searched in :data:`RECORDING_RATE_BAND_BPM` (wider than the supported range, so
    a rate outside it is not read as a harmonic inside it); refused outside [HR_MIN_BPM, HR_MAX_BPM]."""
    hr = estimate_heart_rate_bpm(tu, xu, band_bpm=RECORDING_RATE_BAND_BPM)
    if not HR_MIN_BPM <= hr <= HR_MAX_BPM:
        raise SkinrenderError(
            f"pulse recording {str(csv_path)!r} beats at {hr:.1f} BPM (its spectral peak), outside the supported "
            f"{HR_MIN_BPM} to {HR_MAX_BPM} BPM; retiming it would show another rate than the one recorded; use a "
            f"recording of a heart rate in that range")
    return hr


def _warn_retime(csv_path, hr_rec: float, target: float | None) -> None:
    """A one-line warning when ``target`` retimes the recording by more than :data:`RETIME_WARN_FACTOR`."""
    if target is None or 1.0 / RETIME_WARN_FACTOR <= target / hr_rec <= RETIME_WARN_FACTOR:
        return
    import warnings

    warnings.warn(
        f"pulse recording {str(csv_path)!r} beats at {hr_rec:.1f} BPM; retiming it to {target:g} BPM (--bpm) stretches "
        f"its beat shape {target / hr_rec:.2f}x in time (systole then departs from Bazett's law); omit --bpm to keep "
        f"the recording's own rate", stacklevel=3)


def recorded_pulse(csv_path, t_s, *, heart_rate_bpm=None, invert=False) -> Pulse:
    """A user's recorded blood-volume pulse, resampled to ``t_s`` and
    optionally retimed to ``heart_rate_bpm``.

    The CSV (see :func:`read_pulse_csv` for the accepted columns) must hold a
    blood-volume pulse with systole positive, e.g. a BVP or a PPG already
    inverted; pass ``invert=True`` for a raw light-intensity PPG (systole
    negative).  Steps: resample to a uniform grid at the median sampling rate
    (at most 250 Hz, linear interpolation); detect beats
    (:func:`detect_beats`); keep the whole beats from the first to the last
    onset (at least two) and remove the straight line through their ends so the
    segment loops seamlessly; normalise it to zero mean and unit std; its
    dominant rate is ``HR_rec = 60 * n_beats / duration``.  Frame time t maps to
    recording time ``tau = onset_first + (t * scale mod duration)`` with
    ``scale = heart_rate_bpm / HR_rec`` (1 without a target), i.e. the
    recording is stretched in time so its rate becomes the target and looped
    (at beat onsets) when ``t_s`` outlasts it; values are linearly interpolated.
    """
    t = _check_times(t_s)
    t_rec, v_rec = read_pulse_csv(csv_path)
    if invert:
        v_rec = -v_rec
    target = None if heart_rate_bpm is None else _check_heart_rate(heart_rate_bpm)
    fs = min(1.0 / float(np.median(np.diff(t_rec))), 250.0)
    tu, xu, fs = _uniform(t_rec, v_rec, fs)
    hr_own = _recording_rate(csv_path, tu, xu)
    hr_spec = estimate_heart_rate_bpm(tu, xu)
    onsets, _ = detect_beats(tu, xu, heart_rate_bpm=hr_spec)
    if onsets.size < 3:
        raise SkinrenderError(
            f"pulse recording {str(csv_path)!r}: found {max(onsets.size - 1, 0)} whole beat(s); need at least two. "
            f"Use a longer or cleaner recording (systole positive; invert=True for raw intensity PPG)"
        )
    seg_start, seg_end = float(onsets[0]), float(onsets[-1])
    length = seg_end - seg_start
    n_beats = int(onsets.size - 1)
    hr_rec = 60.0 * n_beats / length
    if not (HR_MIN_BPM <= hr_rec <= HR_MAX_BPM):
        raise SkinrenderError(
            f"pulse recording {str(csv_path)!r} has a pulse rate of {hr_rec:.1f} BPM, outside the supported "
            f"{HR_MIN_BPM} to {HR_MAX_BPM} BPM"
        )
    tau_grid, y, mean, std = _loop_segment(tu, xu, fs, seg_start, length)
    scale = 1.0 if target is None else target / hr_rec
    _warn_retime(csv_path, hr_rec, target)
    tau = seg_start + np.mod(t * scale, length)
    value = np.interp(tau, tau_grid, y)
    beat_times = _looped_onsets(onsets[:-1] - seg_start, length, scale, t)
    raw = Path(os.fspath(csv_path)).read_bytes()
    params = {
        "waveform": "recorded",
        "csv_path": str(os.fspath(csv_path)),
        "csv_sha256": hashlib.sha256(raw).hexdigest(),
        "invert": bool(invert),
        "n_samples": int(t_rec.size),
        "sampling_rate_hz": fs,
        "recording_rate_bpm_beats": hr_rec,
        "recording_rate_bpm_spectrum": hr_spec,
        "recording_rate_bpm_wide_band": hr_own,
        "recording_rate_band_bpm": list(RECORDING_RATE_BAND_BPM),
        "target_heart_rate_bpm": target,
        "time_scale": scale,
        "n_beats_in_loop": n_beats,
        "loop_s": [seg_start, seg_end],
        "looped": bool(float(t.max()) * scale >= length or float(t.min()) < 0),
        "peak_to_peak": float(y.max() - y.min()),
        "normalisation": {"mean": mean, "std": std},
        "sign_convention": "blood-volume pulse, systole positive, zero mean, unit std over whole beats",
    }
    hr = target if target is not None else hr_rec
    return Pulse(t_s=t, value=value, heart_rate_bpm=hr, beat_times_s=beat_times, kind="recorded", params=params)


def make_pulse(waveform, t_s, heart_rate_bpm, **kw) -> Pulse:
    """Dispatch: ``'data'`` -> :func:`data_pulse`, ``'sine'`` -> :func:`sine_pulse`,
    a path ending in ``.csv`` -> :func:`recorded_pulse` (``heart_rate_bpm`` is the
    retiming target there and may be None).

    >>> make_pulse("sine", frame_times(5.0, 30.0), 60.0).kind
    'sine'
    >>> make_pulse("square", [0.0], 60.0)
    Traceback (most recent call last):
    ...
    skinrender.errors.SkinrenderError: waveform must be 'data', 'sine' or a path to a .csv recording, got 'square'
    """
    name = os.fspath(waveform) if isinstance(waveform, (str, os.PathLike)) else waveform
    if isinstance(name, str) and name.lower() in ("data", "sine"):
        if heart_rate_bpm is None:
            raise SkinrenderError(f"waveform {name!r} needs heart_rate_bpm ({HR_MIN_BPM} to {HR_MAX_BPM} BPM)")
        fn = data_pulse if name.lower() == "data" else sine_pulse
        try:
            return fn(t_s, heart_rate_bpm, **kw)
        except TypeError as exc:
            raise SkinrenderError(f"bad option for waveform {name!r}: {exc}") from None
    if isinstance(name, str) and name.lower().endswith(".csv"):
        try:
            return recorded_pulse(name, t_s, heart_rate_bpm=heart_rate_bpm, **kw)
        except TypeError as exc:
            raise SkinrenderError(f"bad option for a recorded waveform: {exc}") from None
    raise SkinrenderError(f"waveform must be 'data', 'sine' or a path to a .csv recording, got {waveform!r}")
