"""Image space vs model space: the rendered chart's pulse colour vs skinrender.analysis.weights, and vs eqs. (1)-(3)."""

import numpy as np
import pytest

pytestmark = pytest.mark.render


@pytest.fixture(scope="module")
def check():
    from skinrender.analysis.weight_check import rendered_weight_check

    return rendered_weight_check(resolution=(96, 64), spp=16, seed=3)


def test_flat_patches_agree_with_the_model(check):
    for row in check["rows"]:
        # same LUT, same pulse model: the rendered change points where the model's does (flat patch, D65, sRGB film)
        assert row["angle_image_vs_model_linear_deg"] < 1.0, row
        np.testing.assert_allclose(row["image_weights_linear"], row["model_weights_linear"], atol=0.01)
        assert row["pixels"] > 50


def test_paper_weights_error_grows_with_melanin(check):
    rows = {r["skin_type"]: r for r in check["rows"]}
    assert rows["VI"]["angle_vs_paper_encoded_deg_median"] > rows["I"]["angle_vs_paper_encoded_deg_median"] + 10
    # one additive gamma for everyone over-predicts dark skin and under-predicts light skin
    assert rows["VI"]["magnitude_error_with_global_gamma"] > 0 > rows["I"]["magnitude_error_with_global_gamma"]
    # darker at systole in every patch (negative change of the encoded green)
    assert all(r["change_code_values_green"] < 0 for r in check["rows"])


def test_avatar_check_on_a_small_bundle(tmp_path):
    """The avatar variant of the check runs on a rendered bundle and finds the paper's triple off the physics."""
    from skinrender.analysis.weight_check import rendered_avatar_weight_check
    from tests.helpers import make_sphere_bundle

    bundle = make_sphere_bundle(tmp_path / "sphere")
    r = rendered_avatar_weight_check(bundle, resolution=(48, 48), spp=8)
    assert r["skin_pixels"] > 200 and r["rows"]
    row = r["rows"][0]
    assert row["skin_type"] == "II"  # the bundle's melanin map is 0.05 everywhere
    assert 5 < row["angle_vs_paper_encoded_deg_median"] < 60
    assert all(v < 0 for v in row["mean_change_code_values"])  # darker at systole
