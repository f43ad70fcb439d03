"""Tests of skinrender.colorimetry: spectra -> white-balanced linear channel values."""

import subprocess
import sys

import numpy as np
import pytest

from skinrender import colorimetry as cm
from skinrender.errors import SkinrenderError

WL = np.arange(360.0, 831.0, 5.0)


@pytest.mark.parametrize("sensor", cm.DEFAULT_SENSORS)
@pytest.mark.parametrize("illuminant", list(cm.DEFAULT_ILLUMINANTS) + ["LED-B1", "FL11"])
def test_perfect_white_is_one(illuminant, sensor):
    # srgb: the IEC 61966-2-1 matrix has 4 digits, so D65's white comes to 1 +- 2e-4
    c = cm.channel_response(np.ones_like(WL), WL, illuminant, sensor)
    tol = 3e-4 if sensor == "srgb" else 1e-12
    np.testing.assert_allclose(c, 1.0, atol=tol)


def test_response_is_linear_in_reflectance():
    rng = np.random.default_rng(1)
    r1, r2 = rng.uniform(0, 1, WL.size), rng.uniform(0, 1, WL.size)
    for sensor in cm.DEFAULT_SENSORS:
        f = lambda r: cm.channel_response(r, WL, "FL2", sensor)  # noqa: E731
        np.testing.assert_allclose(f(0.3 * r1 + 0.5 * r2), 0.3 * f(r1) + 0.5 * f(r2), rtol=1e-12)
    batch = cm.channel_response(np.stack([r1, r2]), WL, "A", "nikon")
    assert batch.shape == (2, 3)
    np.testing.assert_allclose(batch[1], cm.channel_response(r2, WL, "A", "nikon"))


@pytest.mark.filterwarnings("ignore:Aligning")
@pytest.mark.parametrize("illuminant", ["D65", "A", "LED-B3", "FL2"])
def test_srgb_matches_colour_science_reference_path(illuminant):
    """Independent path: colour.sd_to_XYZ (ASTM E308 integration) + colour.XYZ_to_RGB with CAT02.

    Tolerance 5e-3: the two integrate the same tables with different schemes (trapezoid on 5 nm here)."""
    import colour

    sd = colour.SDS_COLOURCHECKERS["ColorChecker N Ohta"]["dark skin"]
    refl = np.interp(WL, sd.wavelengths, sd.values)
    ours = cm.channel_response(refl, WL, illuminant, "srgb")
    ill = colour.SDS_ILLUMINANTS[illuminant]
    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]
    XYZ = colour.sd_to_XYZ(sd, cmfs, ill) / 100.0
    XYZ_w = colour.sd_to_XYZ(colour.sd_ones(), cmfs, ill) / 100.0
    ref = colour.XYZ_to_RGB(XYZ, "sRGB", illuminant=colour.XYZ_to_xy(XYZ_w), chromatic_adaptation_transform="CAT02")
    np.testing.assert_allclose(ours, ref, atol=5e-3)


def test_camera_ignores_light_outside_its_sensitivity():
    # the NPL Sigma SDMerill table covers 400-680 nm: a change at 700-830 nm must not register
    base = np.full(WL.size, 0.4)
    bumped = base.copy()
    bumped[WL >= 700] = 0.9
    a = cm.channel_response(base, WL, "D65", "sigma")
    b = cm.channel_response(bumped, WL, "D65", "sigma")
    np.testing.assert_allclose(a, b, rtol=1e-12)
    assert not np.allclose(cm.channel_response(base, WL, "D65", "srgb"),
                           cm.channel_response(bumped, WL, "D65", "srgb"), rtol=1e-6)


def test_srgb_transfer_function_iec_61966_2_1():
    # IEC 61966-2-1:1999: knee at linear 0.0031308 <-> encoded 0.04045 (12.92 x 0.0031308)
    assert cm.encode_srgb(0.0031308) == pytest.approx(0.0404499, abs=1e-6)
    assert cm.encode_srgb(1.0) == pytest.approx(1.0, abs=1e-12)
    assert cm.encode_srgb(0.5) == pytest.approx(1.055 * 0.5 ** (1 / 2.4) - 0.055, abs=1e-12)
    x = np.linspace(0, 1, 101)
    np.testing.assert_allclose(cm.decode_srgb(cm.encode_srgb(x)), x, atol=1e-12)


def test_names_and_errors():
    assert cm.illuminant_name("led") == "LED-B3"
    assert cm.illuminant_name("d65") == "D65"
    assert cm.sensor_name("Nikon") == "Nikon 5100 (NPL)"
    assert cm.sensor_name("Sigma SDMerill (NPL)") == "Sigma SDMerill (NPL)"
    with pytest.raises(SkinrenderError, match="unknown illuminant"):
        cm.channel_response(np.ones_like(WL), WL, "candle", "srgb")
    with pytest.raises(SkinrenderError, match="unknown sensor"):
        cm.channel_response(np.ones_like(WL), WL, "D65", "iphone")
    with pytest.raises(SkinrenderError, match="must match"):
        cm.channel_response(np.ones(10), WL, "D65", "srgb")
    with pytest.raises(SkinrenderError, match="ascending"):
        cm.channel_response(np.ones(3), [500.0, 400.0, 600.0], "D65", "srgb")
    assert "CAT02" in cm.describe_pipeline("A", "srgb")
    assert "raw" in cm.describe_pipeline("A", "nikon")


def test_numpy_modules_do_not_import_mitsuba():
    code = ("import sys, skinrender.colorimetry, skinrender.analysis.weights; "
            "assert 'mitsuba' not in sys.modules and 'drjit' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_srgb_transfer_is_iec_61966_2_1_and_matches_colour_science():
    """The package's one sRGB transfer: IEC 61966-2-1 (sRGB 0.5 is linear 0.21404), equal to colour-science's."""
    import colour

    from skinrender.colorimetry import decode_srgb, encode_srgb

    v = np.linspace(0, 1, 1001)
    np.testing.assert_allclose(decode_srgb(v), colour.models.eotf_sRGB(v), atol=1e-12)
    np.testing.assert_allclose(encode_srgb(v), colour.models.eotf_inverse_sRGB(v), atol=1e-12)
    np.testing.assert_allclose(encode_srgb(decode_srgb(v)), v, atol=1e-12)
    assert float(decode_srgb(0.5)) == pytest.approx(0.21404, abs=1e-5)
    f32 = np.linspace(0, 1, 11, dtype=np.float32)
    assert encode_srgb(f32).dtype == np.float32 and decode_srgb(f32).dtype == np.float32
    # unclipped: the curve continues above 1 and linearly below 0
    assert float(encode_srgb(2.0, clip=False)) > 1.0 and float(decode_srgb(-0.1, clip=False)) == pytest.approx(-0.1 / 12.92)


def test_luma_bt709():
    from skinrender.colorimetry import luma_bt709

    assert float(luma_bt709([1.0, 1.0, 1.0])) == pytest.approx(1.0)      # ITU-R BT.709-6: coefficients sum to 1
    assert float(luma_bt709([0.0, 1.0, 0.0])) == pytest.approx(0.7152)
