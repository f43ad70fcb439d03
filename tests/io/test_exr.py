"""skinrender.io.exr: multichannel EXR round trip with exact header attributes."""

import numpy as np
import pytest

from skinrender.errors import SkinrenderError
from skinrender.io.exr import read_exr, write_exr


def test_round_trip_channels_and_attributes_exact(tmp_path):
    rng = np.random.default_rng(0)
    chans = {name: rng.normal(size=(5, 7)).astype(np.float32)
             for name in ("R", "G", "B", "uv.U", "uv.V", "perfusion", "blood", "skin_mask")}
    pulse = float(rng.normal())  # a full-precision double
    attrs = {"t_s": 1.0 / 30.0, "pulse": pulse, "heart_rate_bpm": 72.5, "frame_index": 41,
             "sequence_id": "abc123", "tiny": 1e-300, "neg": -2.0 ** -40, "flag": True}
    out = tmp_path / "frame.exr"
    write_exr(out, chans, attrs)
    got, gattrs = read_exr(out)
    assert sorted(got) == sorted(chans)
    for k, v in chans.items():
        assert got[k].dtype == np.float32 and np.array_equal(got[k], v), k
    for k in ("t_s", "pulse", "heart_rate_bpm", "tiny", "neg"):
        assert isinstance(gattrs[k], float) and gattrs[k] == attrs[k], k  # exact, stored as doubles
    assert gattrs["frame_index"] == 41 and gattrs["sequence_id"] == "abc123" and gattrs["flag"] == 1
    assert [p.name for p in tmp_path.iterdir()] == ["frame.exr"]  # atomic: no temporary left


def test_numpy_scalars_are_stored_exactly(tmp_path):
    write_exr(tmp_path / "a.exr", {"Y": np.zeros((2, 2))}, {"x": np.float64(0.1), "y": np.float32(0.1), "n": np.int64(3)})
    _, a = read_exr(tmp_path / "a.exr")
    assert a["x"] == 0.1 and a["y"] == float(np.float32(0.1)) and a["n"] == 3


@pytest.mark.parametrize("chans, attrs, match", [
    ({"R": np.zeros((2, 2)), "G": np.zeros((3, 2))}, {}, "shape"),
    ({"R": np.zeros((2, 2, 3))}, {}, "2-D"),
    ({}, {}, "no channels"),
    ({"R": np.zeros((2, 2))}, {"bad": [1, 2]}, "unsupported type"),
    ({"R": np.zeros((2, 2))}, {"channels": "x"}, "reserved"),
    ({"R": np.zeros((2, 2))}, {"big": 2 ** 40}, "32-bit"),
])
def test_bad_input_is_refused_without_leaving_files(tmp_path, chans, attrs, match):
    with pytest.raises(SkinrenderError, match=match):
        write_exr(tmp_path / "x.exr", chans, attrs)
    assert list(tmp_path.iterdir()) == []


def test_missing_and_damaged_files(tmp_path):
    with pytest.raises(SkinrenderError, match="not found"):
        read_exr(tmp_path / "none.exr")
    bad = tmp_path / "bad.exr"
    bad.write_bytes(b"not an exr")
    with pytest.raises(SkinrenderError, match="damaged"):
        read_exr(bad)


def test_every_offered_compression_is_lossless(tmp_path):
    """skinrender.io.exr.COMPRESSIONS: the lossless OpenEXR 2 methods; float32 noise comes back bit-exact."""
    from skinrender.io.exr import COMPRESSIONS, check_compression, read_exr, write_exr

    rng = np.random.default_rng(11)
    ch = {"R": rng.random((17, 23), np.float32), "uv.U": rng.standard_normal((17, 23)).astype(np.float32)}
    for c in COMPRESSIONS:
        write_exr(tmp_path / f"{c}.exr", ch, {"frame_index": 3}, compression=c)
        back, attrs = read_exr(tmp_path / f"{c}.exr")
        assert attrs["frame_index"] == 3 and all(np.array_equal(back[k], ch[k]) for k in ch), c
    with pytest.raises(SkinrenderError, match="choose one of none"):
        check_compression("dwaa")
