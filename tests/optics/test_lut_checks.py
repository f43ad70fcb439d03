"""A loaded look-up table is checked before use (issue 21: a corrupt but loadable table with NaN reflectance was
used, and ``weights`` printed NaN with exit 0): finite, within [0, 1], its grid the one its ``lut_hash`` names, its
content the one its recorded SHA-256 names; otherwise one line saying to run ``skinrender build-lut``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from skinrender.errors import SkinrenderError
from skinrender.optics.lut import SkinLUT, check_lut, content_hash, default_lut_path, load_lut

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("SKINRENDER_CACHE", str(tmp_path))
    return tmp_path


def _save(lut: SkinLUT, path: Path, reflectance=None, *, rehash: bool = False, **params) -> Path:
    """``lut`` with another reflectance and parameters saved at ``path``; ``rehash``: with a matching content hash
    (a damaged table that was re-recorded, so only the value checks can catch it)."""
    bad = SkinLUT(lut.wavelength_nm, lut.melanin_fraction, lut.blood_fraction, lut.so2,
                  lut.reflectance if reflectance is None else reflectance, {**lut.params, **params})
    if rehash:
        bad.params["content_sha256"] = content_hash(bad)
    return bad.save(path)


def _damaged(R: np.ndarray, value: float) -> np.ndarray:
    R = R.copy()
    R[3, 2, 1, 0] = value
    return R


def test_a_table_build_lut_wrote_passes_its_checks(fast_lut):
    lut = fast_lut
    assert lut.params["content_sha256"] == content_hash(lut)
    check_lut(lut, "lut.npz")


@pytest.mark.parametrize("value, rehash, match", [
    (np.nan, False, "not finite"),
    (np.nan, True, "1 reflectance values are not finite"),
    (np.inf, True, "not finite"),
    (1.5, True, r"outside \[0, 1\]"),
    (-0.01, True, r"outside \[0, 1\]"),
    (0.123, False, "differs from its recorded SHA-256"),        # plausible, but not what was built
])
@pytest.mark.parametrize("build_if_missing", [True, False])
def test_a_damaged_cached_table_is_refused_with_the_command_to_rebuild_it(fast_lut, cache, value, rehash, match,
                                                                          build_if_missing):
    lut = fast_lut
    path = _save(lut, default_lut_path(fast=True), _damaged(lut.reflectance, value), rehash=rehash)
    with pytest.raises(SkinrenderError, match=match) as e:
        load_lut(path, build_if_missing=build_if_missing)
    assert "`skinrender build-lut --fast`" in str(e.value) and "\n" not in str(e.value)


def test_a_table_elsewhere_is_refused_with_its_own_path(fast_lut, tmp_path):
    lut = fast_lut
    path = _save(lut, tmp_path / "mine.npz", _damaged(lut.reflectance, np.nan))
    with pytest.raises(SkinrenderError, match=rf"delete it and run `skinrender build-lut -o {path}`"):
        load_lut(path)


def test_a_grid_that_is_not_the_recorded_one_is_refused(fast_lut, tmp_path):
    lut = fast_lut
    moved = SkinLUT(lut.wavelength_nm + 1.0, lut.melanin_fraction, lut.blood_fraction, lut.so2, lut.reflectance,
                    dict(lut.params))
    moved.params["content_sha256"] = content_hash(moved)
    moved.save(tmp_path / "moved.npz")
    with pytest.raises(SkinrenderError, match="its grid is not the one its recorded lut_hash names"):
        load_lut(tmp_path / "moved.npz", build_if_missing=False)


def test_a_table_without_a_content_hash_is_rebuilt_or_refused(fast_lut, cache):
    lut = fast_lut
    params = {k: v for k, v in lut.params.items() if k != "content_sha256"}
    path = default_lut_path(fast=True)
    SkinLUT(lut.wavelength_nm, lut.melanin_fraction, lut.blood_fraction, lut.so2, lut.reflectance, params).save(path)
    with pytest.raises(SkinrenderError, match="before tables recorded a content hash; run `skinrender build-lut"):
        load_lut(path, build_if_missing=False)
    rebuilt = load_lut(path)
    assert rebuilt.params["content_sha256"] == content_hash(rebuilt)
    np.testing.assert_array_equal(rebuilt.reflectance, lut.reflectance)


@pytest.mark.parametrize("params_json", ["[1, 2]", "3", '"text"'])
def test_parameters_that_are_not_an_object_cannot_be_read(fast_lut, tmp_path, params_json):
    lut = fast_lut
    path = tmp_path / "odd.npz"
    with open(path, "wb") as fh:
        np.savez(fh, wavelength_nm=lut.wavelength_nm, melanin_fraction=lut.melanin_fraction,
                 blood_fraction=lut.blood_fraction, so2=lut.so2, reflectance=lut.reflectance,
                 params_json=np.array(params_json))
    with pytest.raises(SkinrenderError, match="cannot read the skin look-up table"):
        load_lut(path, build_if_missing=False)


def test_non_finite_axes_are_refused(fast_lut):
    lut = fast_lut
    wl = lut.wavelength_nm.copy()
    wl[-1] = np.nan
    with pytest.raises(SkinrenderError, match="finite"):
        SkinLUT(wl, lut.melanin_fraction, lut.blood_fraction, lut.so2, lut.reflectance)


@pytest.mark.slow
def test_weights_with_a_nan_table_is_one_error_line(fast_lut, tmp_path):
    lut = fast_lut
    env = {k: v for k, v in os.environ.items() if k != "SKINRENDER_DEBUG"}
    env.update(SKINRENDER_CACHE=str(tmp_path), PYTHONPATH=str(REPO))
    target = subprocess.run([sys.executable, "-c", "from skinrender.optics.lut import default_lut_path; "
                             "print(default_lut_path())"], env=env, capture_output=True, text=True, check=True)
    _save(lut, Path(target.stdout.strip()), _damaged(lut.reflectance, np.nan), rehash=True)
    r = subprocess.run([sys.executable, "-m", "skinrender.cli.main", "weights", "--skin-type", "III"], env=env,
                       capture_output=True, text=True, timeout=300, cwd=tmp_path)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "nan" not in r.stdout.lower(), (r.stdout, r.stderr)
    assert lines[0].startswith("skinrender: error: the skin look-up table") and "`skinrender build-lut`" in lines[0]
