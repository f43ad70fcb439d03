"""The preview denoiser (skinrender.render.denoise): Intel Open Image Denoise, and the secant that keeps the pulse."""

from __future__ import annotations

import numpy as np
import pytest

from skinrender.errors import SkinrenderError
from skinrender.render.denoise import denoise_frame, denoise_sequence


def _scene(rng, shape=(48, 64)):
    """A smooth linear image (albedo x shading), its albedo and a flat normal, and Monte-Carlo-like noise."""
    yy, xx = np.mgrid[: shape[0], : shape[1]] / np.array(shape).reshape(2, 1, 1)
    albedo = np.stack([0.6 + 0.2 * xx, 0.4 + 0.1 * yy, 0.3 + 0 * xx], -1).astype(np.float32)
    shading = (0.5 + 0.5 * np.cos(2 * xx))[..., None].astype(np.float32)
    normal = np.broadcast_to(np.array([0, 0, 1], np.float32), albedo.shape).copy()
    clean = albedo * shading
    noisy = clean * rng.gamma(4.0, 0.25, clean.shape).astype(np.float32)  # mean 1: unbiased, as a path tracer's
    return clean, noisy, albedo, normal


def test_denoising_removes_noise_and_keeps_the_level():
    clean, noisy, albedo, normal = _scene(np.random.default_rng(3))
    out = denoise_frame(noisy, albedo, normal)
    err = lambda a: np.abs(a - clean).mean() / clean.mean()  # noqa: E731
    assert err(out) < 0.3 * err(noisy)
    assert out.mean() == pytest.approx(clean.mean(), rel=0.03)


def test_sequence_secant_is_exact_at_the_ends_and_linear_between():
    """A fast-path sequence F(p) = I + p G: frames at the lowest and highest pulse are the denoised frames
    themselves; between them the frame moves linearly with p."""
    rng = np.random.default_rng(4)
    clean, noisy, albedo, normal = _scene(rng)
    grad = -0.02 * noisy
    pulses = np.array([0.3, -1.2, 2.0, 0.9, -0.4])
    frame_at = lambda n: noisy + np.float32(pulses[n]) * grad  # noqa: E731
    den = denoise_sequence(frame_at, pulses, albedo, normal)
    assert np.allclose(den(1), denoise_frame(frame_at(1), albedo, normal), atol=1e-6)
    assert np.allclose(den(2), denoise_frame(frame_at(2), albedo, normal), atol=1e-6)
    t = (pulses[0] - pulses[1]) / (pulses[2] - pulses[1])
    assert np.allclose(den(0), den(1) + np.float32(t) * (den(2) - den(1)), atol=1e-5)
    change = (den(2) - den(1)).mean() / (frame_at(2) - frame_at(1)).mean()
    assert change == pytest.approx(1.0, abs=0.05)  # the pulse's size survives denoising


def test_shapes_must_match():
    clean, noisy, albedo, normal = _scene(np.random.default_rng(5))
    with pytest.raises(SkinrenderError, match="must match"):
        denoise_frame(noisy[:-1], albedo, normal)
