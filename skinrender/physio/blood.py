"""The pulse-to-blood model: how the blood-volume pulse ``p(t)`` moves dermal blood (numpy; the skin BSDF's kernel
evaluates the same formula; ``tests/render/test_skin_bsdf.py`` holds the two equal, ``tests/physio/test_blood.py`` tests the
model)::

    k     = max(amplitude * perfusion * pulse, K_MIN)
    blood = blood_0 (1 + k)
    so2   = (so2_0 + k so2_arterial) / (1 + k)          clipped to [0, 1]

The added blood is arterial (``so2_arterial``); the baseline dermal blood is mixed arterio-venous (``so2_0``).
Volumetric blood change is the classical PPG model (J. Allen, "Photoplethysmography and its application in clinical
physiological measurement", Physiol. Meas. 28 (2007) R1).

This module owns the rendered pulse amplitude: its one default (:data:`DEFAULT_AMPLITUDE`), its one validation
(:func:`check_amplitude`) and the arterial saturation default. The scene XML, the BSDF, the weights model and every
command line take them from here.

>>> b, s = effective_blood_so2(0.01, 0.75, 1.0, 1.0)
>>> round(float(b), 6), round(float(s), 6)
(0.0101, 0.752178)
"""

from __future__ import annotations

import numpy as np

from skinrender.checks import bounded_float

__all__ = ["DEFAULT_AMPLITUDE", "MAX_AMPLITUDE", "DEFAULT_SO2_ARTERIAL", "K_MIN", "check_amplitude",
           "check_so2", "effective_blood_so2"]

#: Oxygen saturation of the pulsatile (arterial) blood: 97 %, Guyton & Hall (2016), ch. 41 (normal arterial PO2
#: 95 mmHg).
DEFAULT_SO2_ARTERIAL = 0.97

#: Relative change of dermal blood volume per unit pulse. skinrender's pulse ``p(t)`` has unit standard deviation
#: (:mod:`skinrender.physio.pulse`; the data waveform spans about 3.7 std peak to peak), so 0.01 makes dermal blood
#: swing about 3.7 % peak to peak. A modelling choice, calibrated on the observable: remote-PPG pulse amplitudes on
#: faces are a fraction of a percent of the pixel value (W. Verkruysse, L. O. Svaasand, J. S. Nelson, "Remote
#: plethysmographic imaging using ambient light", Opt. Express 16 (2008) 21434). With the project LUT this gives a
#: peak-to-peak change of the linear green of light skin under D65 of about 1.1 %, 0.5 % of the sRGB-encoded value
#: (``skinrender weights``).
DEFAULT_AMPLITUDE = 0.01

#: Largest accepted amplitude: 0.1 per unit pulse std swings dermal blood by about 37 % peak to peak, ten times the
#: default and an order of magnitude above the pulsatile (AC) fraction of about 1 % of the total PPG signal that
#: Allen (2007, sec. 2) reports; larger values are not a pulse of skin blood.
MAX_AMPLITUDE = 0.1

#: Lower bound of ``k = amplitude * perfusion * pulse``: blood may not vanish.
K_MIN = -0.99


def check_amplitude(value, name: str = "amplitude") -> float:
    """The one validation of a rendered pulse amplitude: a finite number in [0, :data:`MAX_AMPLITUDE`]."""
    return bounded_float(name, value, 0.0, MAX_AMPLITUDE,
                         why=f"relative blood change per unit pulse std (default {DEFAULT_AMPLITUDE:g}; above "
                             f"{MAX_AMPLITUDE:g} is not a skin pulse, Allen 2007)")


def check_so2(value, name: str = "so2") -> float:
    """An oxygen saturation: a finite fraction in [0, 1]."""
    return bounded_float(name, value, 0.0, 1.0, why="a saturation is a fraction")


def effective_blood_so2(blood_0, so2_0, perfusion, pulse, amplitude=DEFAULT_AMPLITUDE,
                        so2_arterial=DEFAULT_SO2_ARTERIAL):
    """Dermal blood fraction and saturation at pulse value ``pulse`` (module docstring; numpy reference of the kernel).

    ``k = max(amplitude * perfusion * pulse, -0.99)``, ``blood = blood_0 (1 + k)``,
    ``so2 = (so2_0 + k so2_arterial) / (1 + k)`` clipped to [0, 1].
    """
    k = np.maximum(np.asarray(amplitude) * perfusion * pulse, K_MIN)
    blood = np.asarray(blood_0) * (1.0 + k)
    so2 = np.clip((so2_0 + k * so2_arterial) / (1.0 + k), 0.0, 1.0)
    return blood, so2
