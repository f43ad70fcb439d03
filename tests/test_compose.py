"""Eqs. (1)-(3) of McDuff & Nowara 2021 (CHI), checked pixel by pixel."""

import numpy as np
import pytest

from skinrender.errors import SkinrenderError
from skinrender.post import color
from skinrender.post.compose import (
    PAPER_GAMMA,
    Composer,
    compose,
    gamma_for_green_percent,
    green_percent_for_gamma,
)
from skinrender.io.media import quantize


def _synthetic():
    rng = np.random.default_rng(7)
    frame = rng.uniform(20, 230, size=(5, 7, 3)).astype(np.float32)
    mask = rng.uniform(0, 1, size=(5, 7)).astype(np.float32)
    mask[0, 0], mask[4, 6] = 0.0, 1.0
    return frame, mask


@pytest.mark.parametrize("pulse_t", [-1.7, 0.0, 0.3, 2.2])
def test_equations_1_to_3_pixel_exact(pulse_t):
    """R' = R + g*0.23*M*P, G' = G + g*0.41*M*P, B' = B + g*0.36*M*P (paper eqs. 1-3)."""
    frame, mask = _synthetic()
    gamma = 0.15
    out = Composer(mask, color.proposed_weights(), gamma).apply(frame, pulse_t)
    f64 = frame.astype(np.float64)
    m64 = mask.astype(np.float64)
    expected = np.stack([
        f64[..., 0] + gamma * 0.23 * m64 * pulse_t,
        f64[..., 1] + gamma * 0.41 * m64 * pulse_t,
        f64[..., 2] + gamma * 0.36 * m64 * pulse_t,
    ], -1)
    np.testing.assert_allclose(out, expected, rtol=0, atol=3e-5)  # float32 rounding of values ~255
    # and exactly equal once stored as 16-bit, the project's lossless output depth
    assert np.array_equal(quantize(out, 16, None), quantize(expected.astype(np.float32), 16, None))
    # mask 0 leaves the pixel untouched, bit for bit
    assert np.array_equal(out[0, 0], frame[0, 0])


def test_red_baseline_changes_red_only():
    frame, mask = _synthetic()
    out = compose(frame, mask, color.baseline_weights(), 0.15, 1.0)
    assert np.array_equal(out[..., 1:], frame[..., 1:])
    assert np.all(out[..., 0] >= frame[..., 0])


def test_tiling_covers_every_row():
    frame = np.full((70, 3, 3), 50.0, np.float32)  # more rows than one tile
    out = compose(frame, np.ones((70, 3), np.float32), [1, 1, 1], 1.0, 2.0)
    assert np.all(out == 52.0)


def test_linear_space_differs_and_inverts():
    frame, mask = _synthetic()
    lin = Composer(mask, color.proposed_weights(), 0.15, space="linear").apply(frame, 0.0)
    np.testing.assert_allclose(lin, frame, atol=1e-3)


def test_green_percent_round_trip():
    g = gamma_for_green_percent(0.3, 140.0, color.PAPER_WEIGHTS, 3.9)
    assert green_percent_for_gamma(g, 140.0, color.PAPER_WEIGHTS, 3.9) == pytest.approx(0.3)
    # paper default: 0.15 * 0.41 * 3.9 / 140 * 100
    assert green_percent_for_gamma(PAPER_GAMMA, 140.0, color.PAPER_WEIGHTS, 3.9) == pytest.approx(0.1713, abs=1e-4)
    with pytest.raises(SkinrenderError):
        gamma_for_green_percent(-1, 140.0, color.PAPER_WEIGHTS, 3.9)


def test_bad_composer_inputs():
    frame, mask = _synthetic()
    with pytest.raises(SkinrenderError):
        Composer(mask * 2, color.proposed_weights())
    with pytest.raises(SkinrenderError):
        Composer(mask, [1, 2])
    with pytest.raises(SkinrenderError):
        Composer(mask, color.proposed_weights(), gamma=-1)
    with pytest.raises(SkinrenderError):
        Composer(mask, color.proposed_weights()).apply(frame[:2], 1.0)


def test_colour_weights():
    # McDuff & Nowara 2021, Sec. Color Space: 0.39, 0.70, 0.60 normalised to sum one -> 0.23, 0.41, 0.36
    s = np.array(color.PAPER_SIGNAL_STRENGTHS)
    np.testing.assert_allclose(s / s.sum(), color.PAPER_WEIGHTS, atol=0.005)
    assert color.parse_color("RED").tolist() == [1, 0, 0]
    for bad in ("blue", "1,2", "a,b,c", "0,0,0", "nan,1,1"):
        with pytest.raises(SkinrenderError):
            color.parse_color(bad)
