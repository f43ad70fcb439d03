"""UV-space helpers: bilinear sampling and nearest-texel fill (skinrender.avatar.texture)."""

from __future__ import annotations

import numpy as np
import pytest

from skinrender.avatar.texture import nearest_fill, sample_bilinear
from skinrender.errors import SkinrenderError


def test_bilinear_is_exact_on_a_plane_and_at_texel_centres():
    rng = np.random.default_rng(0)
    rr, cc = np.mgrid[:5, :7].astype(np.float64)
    plane = 0.3 + 0.25 * cc - 0.5 * rr                      # bilinear interpolation reproduces planes
    col, row = rng.uniform(0, 6, 50), rng.uniform(0, 4, 50)
    np.testing.assert_allclose(sample_bilinear(plane, col, row), 0.3 + 0.25 * col - 0.5 * row, atol=1e-12)
    img = rng.uniform(0, 1, (5, 7))
    np.testing.assert_array_equal(sample_bilinear(img, np.array([3.0]), np.array([2.0])), img[2, 3])
    # halfway between four texels: their mean
    assert sample_bilinear(img, np.array([1.5]), np.array([0.5]))[0] == pytest.approx(img[0:2, 1:3].mean())


def test_bilinear_clamps_at_the_edges_and_samples_each_colour_channel():
    img = np.arange(12, dtype=np.float64).reshape(3, 4)
    np.testing.assert_array_equal(sample_bilinear(img, np.array([-3.0, 9.0]), np.array([-1.0, 5.0])),
                                  [img[0, 0], img[2, 3]])
    rgb = np.stack([img, 2 * img, -img], -1)
    col, row = np.array([[0.25, 2.5]]), np.array([[1.0, 0.75]])
    out = sample_bilinear(rgb, col, row)
    assert out.shape == (1, 2, 3)
    grey = sample_bilinear(img, col, row)
    np.testing.assert_allclose(out, np.stack([grey, 2 * grey, -grey], -1), atol=1e-12)


def test_nearest_fill_copies_the_nearest_valid_texel():
    values = np.zeros((4, 6))
    valid = np.zeros((4, 6), bool)
    values[0, 0], valid[0, 0] = 1.0, True
    values[3, 5], valid[3, 5] = 2.0, True
    out = nearest_fill(values, valid)
    assert out[0, 1] == 1.0 and out[1, 0] == 1.0 and out[3, 4] == 2.0 and out[2, 5] == 2.0
    assert out[0, 0] == 1.0 and out[3, 5] == 2.0            # valid texels keep their value
    colour = nearest_fill(np.stack([values, -values], -1), valid)
    np.testing.assert_array_equal(colour[..., 1], -out)


def test_nearest_fill_guards():
    values = np.random.default_rng(1).uniform(size=(3, 3))
    assert nearest_fill(values, np.ones((3, 3), bool)) is values       # nothing to fill
    assert nearest_fill(values, np.zeros((3, 3), bool)) is values      # nothing to copy from
    with pytest.raises(SkinrenderError, match="does not match"):
        nearest_fill(values, np.ones((3, 4), bool))
