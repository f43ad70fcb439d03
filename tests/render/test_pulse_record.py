"""skinrender.render.pulse_record: the pulse parameters a loaded scene's skin BSDFs hold, and where each came from."""

import numpy as np
import pytest

from skinrender.physio.blood import DEFAULT_AMPLITUDE, DEFAULT_SO2_ARTERIAL
from skinrender.render import pulse_record as pr

pytestmark = pytest.mark.render


def test_source_rules():
    assert pr.parameter_source("amplitude", DEFAULT_AMPLITUDE, [], []) == "default"
    assert pr.parameter_source("amplitude", float(np.float32(DEFAULT_AMPLITUDE)), ["a"], ["a"]) == "default"
    assert pr.parameter_source("so2", 0.6, ["so2"], ["so2"]) == "command line"
    assert pr.parameter_source("so2", 0.6, ["so2"], ["blood"]) == "scene"
    assert pr.parameter_source("blood", None, ["blood_map"], ["blood_map"]) == "command line"  # a map set by the caller
    assert pr.parameter_source("blood", None, [], []) == "scene"
    assert set(pr.PULSE_MODEL_DEFAULTS) == {"amplitude", "so2_arterial", "so2", "blood"}


@pytest.fixture(scope="module")
def mi():
    from skinrender.errors import SkinrenderError
    from skinrender.render import skin_bsdf
    from skinrender.render.backend import mitsuba

    try:
        skin_bsdf.register_skin_bsdf(lut=_flat_lut())
    except SkinrenderError as exc:  # pragma: no cover - machine without a backend
        pytest.skip(f"Mitsuba backend unavailable: {exc}")
    return mitsuba()


def _flat_lut():
    from types import SimpleNamespace

    wl = np.arange(350.0, 841.0, 10.0)
    return SimpleNamespace(wavelength_nm=wl, melanin_fraction=np.array([0.0, 0.5]),
                           blood_fraction=np.array([0.0, 0.1]), so2=np.array([0.0, 1.0]), params={},
                           reflectance=np.full((len(wl), 2, 2, 2), 0.4, np.float32))


def test_record_names_nested_bsdfs_by_their_id_and_flags_maps(mi):
    bitmap = mi.TensorXf(np.full((2, 2, 1), 0.02, np.float32))
    scene = mi.load_dict({
        "type": "scene",
        "face": {"type": "blendbsdf", "weight": 0.5, "other": {"type": "diffuse"},
                 "skin": {"type": "skin", "id": "face_skin", "amplitude": 0.03, "so2": 0.6,
                          "blood": {"type": "bitmap", "data": bitmap, "raw": True}}},
        "ball": {"type": "sphere", "bsdf": {"type": "ref", "id": "face"}},
    })
    params = mi.traverse(scene)
    assert pr.skin_bsdfs(params) == {"face_skin": "face.bsdf_1"}
    record = pr.pulse_parameter_record(params, {"face_skin": {"amplitude": ["amp"], "blood": ["blood_map"]}},
                                       caller_set=["amp"])
    assert record == {"face_skin": {
        "amplitude": {"value": 0.03, "source": "command line"},
        "so2_arterial": {"value": DEFAULT_SO2_ARTERIAL, "source": "default"},
        "so2": {"value": 0.6, "source": "scene"},
        "blood": {"value": None, "source": "scene", "map": True},
    }}
    assert pr.pulse_parameter_record(mi.traverse(mi.load_dict({"type": "scene"}))) == {}
