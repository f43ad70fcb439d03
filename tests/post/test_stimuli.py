"""skinrender.post.stimuli: every bad request is refused before any clip is made."""

import time

import pytest

from skinrender.errors import NoFaceError, SkinrenderError
from skinrender.post.stimuli import STIMULI_NO_FACE_HINT, check_heart_rates, write_stimuli


@pytest.mark.parametrize("rates, words", [
    ([60, 60], "--bpm lists 60 BPM more than once"),
    ([60, 90, 60.0, 90], "--bpm lists 60, 90 BPM more than once"),
    ([60.0000001, 60.0000002], "lists 60 BPM more than once"),          # the same clip name, 60bpm
    ([60, 300], "--bpm must be a finite number in [40, 180] (got 300)"),
    ([float("nan")], "--bpm must be a finite number"),
    ([], "--bpm needs at least one heart rate"),
])
def test_bad_heart_rates_are_refused(rates, words):
    with pytest.raises(SkinrenderError) as e:
        check_heart_rates(rates)
    assert words in str(e.value)


def test_good_heart_rates_pass():
    assert check_heart_rates((60, 90.5, "120")) == (60.0, 90.5, 120.0)


def test_rates_and_face_are_checked_before_any_work(small_rgb_png, tmp_path):
    out = tmp_path / "st"
    t0 = time.perf_counter()
    with pytest.raises(SkinrenderError, match="more than once"):
        write_stimuli(small_rgb_png, out, heart_rates_bpm=(60, 60), duration_s=1.0, fps=10.0, progress=False)
    with pytest.raises(NoFaceError) as e:
        write_stimuli(small_rgb_png, out, duration_s=1.0, fps=10.0, progress=False)
    assert time.perf_counter() - t0 < 20.0
    msg = str(e.value)
    assert msg == f"no face found in '{small_rgb_png.name}'; {STIMULI_NO_FACE_HINT}" and "--mask" not in msg
    assert sorted(p.name for p in tmp_path.iterdir()) == [small_rgb_png.name]      # nothing made, not even original
    index = write_stimuli(small_rgb_png, out, conditions=("original",), duration_s=1.0, fps=10.0, progress=False)
    assert [c["file"] for c in index["clips"]] == ["original.mkv"]                   # needs no face
