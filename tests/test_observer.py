"""The pulse is real to an outside observer.

An rPPG network trained on real people (open-rppg's pretrained EfficientPhys, trained
on the RLAP recordings) watches the proposed animation of scikit-image's
astronaut photo and must report the animated heart rate within +-2 BPM; on the
unanimated clip it must report a low signal-quality index (SQI, open-rppg's
autocorrelation measure in [0, 1]).
"""

import pytest

from skinrender.analysis.observer import observe_video
from skinrender.post.animate import AnimateOptions, animate

pytestmark = pytest.mark.slow

#: SQI below which a clip counts as "no pulse found": the unanimated astronaut measured 0.11, animated clips 0.33-0.79.
LOW_SQI = 0.2


@pytest.fixture(scope="module")
def clips(astronaut_png, tmp_path_factory):
    d = tmp_path_factory.mktemp("observer")
    out = {}
    for cond, bpm in (("proposed", 60), ("proposed", 90), ("proposed", 120), ("original", 90),
                      ("physical", 60), ("physical", 90), ("physical", 120)):
        p = d / f"{cond}_{bpm}.mkv"
        opts = AnimateOptions(condition="proposed" if cond == "physical" else cond, heart_rate_bpm=bpm, duration_s=10,
                              fps=30, color="physical" if cond == "physical" else None)
        animate(astronaut_png, p, opts, progress=False)
        out[(cond, bpm)] = p
    return out


@pytest.mark.parametrize("mode", ["proposed", "physical"])
@pytest.mark.parametrize("bpm", [60, 90, 120])
def test_observer_finds_the_animated_rate(clips, bpm, mode):
    r = observe_video(clips[(mode, bpm)])
    assert r["heart_rate_bpm"] == pytest.approx(bpm, abs=2.0), r
    assert r["sqi"] > LOW_SQI, r


def test_original_clip_has_low_signal_quality(clips):
    r = observe_video(clips[("original", 90)])
    assert r["sqi"] < LOW_SQI, r
    animated = observe_video(clips[("proposed", 90)])
    assert animated["sqi"] > 2 * r["sqi"], (animated, r)


@pytest.mark.parametrize("case, match", [
    ("malformed", "not valid JSON"), ("empty", "not valid JSON"), ("no_fps", "no frame rate"),
    ("fps0", "finite number > 0"), ("fps_nan", "finite number > 0"), ("mixed", "one size"), ("zero_byte", "frame_00001.png"),
    ("grey", "RGB"), ("none", "no frame_"),
])
def test_frame_folders_refused_before_the_network(tmp_path, case, match):
    """A frame folder's sidecar and frames are checked; nothing is guessed (these fail before any model loads)."""
    import json

    import imageio.v3 as iio
    import numpy as np

    from skinrender.errors import SkinrenderError

    d = tmp_path / case
    d.mkdir()
    sidecar = {"malformed": "{not json", "empty": "", "no_fps": "{}", "fps0": json.dumps({"fps": 0}),
               "fps_nan": '{"fps": NaN}'}
    if case != "none":
        for i in range(3):
            iio.imwrite(d / f"frame_{i:05d}.png", np.zeros((8, 8) if case == "grey" else (8, 8, 3), np.uint8))
    if case in sidecar:
        (d / "groundtruth.json").write_text(sidecar[case])
    if case == "mixed":
        iio.imwrite(d / "frame_00003.png", np.zeros((9, 8, 3), np.uint8))
    if case == "zero_byte":
        (d / "frame_00001.png").write_bytes(b"")
    with pytest.raises(SkinrenderError, match=match):
        observe_video(d)
