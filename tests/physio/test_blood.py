"""skinrender.physio.blood: the pulse-to-blood model, its one default amplitude and its validation."""

import numpy as np
import pytest

from skinrender.errors import SkinrenderError
from skinrender.physio import blood as B


def test_no_pulse_leaves_blood_and_saturation_unchanged():
    b, s = B.effective_blood_so2(0.02, 0.75, 1.0, 0.0)
    assert float(b) == 0.02 and float(s) == 0.75


def test_added_blood_is_arterial_mass_balance():
    """so2 (1 + k) = so2_0 + k so2_arterial: the oxygenated fraction of the mixture (Allen 2007's volumetric model)."""
    k = 0.05
    b, s = B.effective_blood_so2(0.01, 0.7, 1.0, 1.0, amplitude=k, so2_arterial=0.97)
    assert float(b) == pytest.approx(0.01 * (1 + k))
    assert float(s) * (1 + k) == pytest.approx(0.7 + k * 0.97)
    assert 0.7 < float(s) < 0.97                       # between the two bloods it mixes


def test_more_pulse_more_blood_monotonic_and_never_vanishing():
    pulse = np.linspace(-300, 3, 200)
    b, s = B.effective_blood_so2(0.01, 0.75, 1.0, pulse, amplitude=B.DEFAULT_AMPLITUDE)
    assert np.all(np.diff(b) >= 0) and b.min() == pytest.approx(0.01 * (1 + B.K_MIN)) and b.min() > 0
    assert np.all((s >= 0) & (s <= 1))


def test_perfusion_scales_the_change():
    b_half, _ = B.effective_blood_so2(0.01, 0.75, 0.5, 1.0)
    b_full, _ = B.effective_blood_so2(0.01, 0.75, 1.0, 1.0)
    assert float(b_half) - 0.01 == pytest.approx(0.5 * (float(b_full) - 0.01))


@pytest.mark.parametrize("bad", [-0.01, B.MAX_AMPLITUDE * 1.01, float("nan"), float("inf"), "x", None])
def test_check_amplitude_refuses(bad):
    with pytest.raises(SkinrenderError, match="amplitude"):
        B.check_amplitude(bad)


def test_check_amplitude_accepts_the_range_and_so2_is_a_fraction():
    assert B.check_amplitude(0) == 0.0 and B.check_amplitude(B.MAX_AMPLITUDE) == B.MAX_AMPLITUDE
    assert B.check_amplitude(str(B.DEFAULT_AMPLITUDE)) == B.DEFAULT_AMPLITUDE
    assert B.check_so2(0.97) == 0.97
    with pytest.raises(SkinrenderError, match="so2"):
        B.check_so2(1.2)
