"""Outputs that keep a sub-code-value pulse; inputs with clear errors."""


import imageio.v3 as iio
import numpy as np
import pytest

from skinrender.errors import SkinrenderError
from skinrender.io.images import read_image_array
from skinrender.io.media import FrameWriter, LossWarning, open_source, quantize, read_video_frames


def _frames(n=4, h=24, w=32):
    rng = np.random.default_rng(3)
    base = rng.uniform(10, 240, (h, w, 3)).astype(np.float32)
    return [base + np.float32(0.3 * i) for i in range(n)]


def test_ffv1_16bit_is_lossless(tmp_path):
    out = tmp_path / "clip.mkv"
    frames = _frames()
    with FrameWriter(out, fps=30, width=32, height=24) as w:
        for f in frames:
            w.write(f)
        w.finish()
    assert w.description["bits_per_channel"] == 16 and not w.description["dithered"]
    back = list(read_video_frames(out))
    assert len(back) == len(frames)
    for f, b in zip(frames, back):
        # 16-bit storage: error at most half a 16-bit step = 0.5/257 code values
        assert np.abs(b - f).max() <= 0.5 / 257 + 1e-4
    src = open_source(out)
    assert src.kind == "video" and src.fps == pytest.approx(30) and src.bit_depth == 16
    assert not list(tmp_path.glob(".*part*"))


def test_png16_folder(tmp_path):
    out = tmp_path / "frames"
    with FrameWriter(out, fps=30, width=32, height=24, frame_format="png16") as w:
        for f in _frames(3):
            w.write(f)
        w.finish()
    files = sorted(out.glob("frame_*.png"))
    assert len(files) == 3
    a = read_image_array(files[1])
    assert a.dtype == np.uint16 and a.shape == (24, 32, 3)
    np.testing.assert_allclose(a / 257.0, _frames(3)[1], atol=0.5 / 257 + 1e-4)


def test_8bit_output_warns_and_dithers(tmp_path):
    out = tmp_path / "clip.mp4"
    with pytest.warns(LossWarning):
        w = FrameWriter(out, fps=30, width=32, height=24)
    assert w.dither and w.bits == 8


def test_dither_keeps_sub_lsb_mean():
    """TPDF dither: the mean of many quantised pixels tracks a 0.3-LSB offset (Vanderkooy & Lipshitz 1987)."""
    rng = np.random.default_rng(0)
    flat = np.full((200, 200, 3), 100.3, np.float32)
    assert quantize(flat, 8, None).mean() == 100.0  # without dither the offset is lost
    assert quantize(flat, 8, rng).mean() == pytest.approx(100.3, abs=0.01)


def test_interrupted_write_leaves_nothing(tmp_path):
    out = tmp_path / "clip.mkv"
    with pytest.raises(RuntimeError):
        with FrameWriter(out, fps=30, width=32, height=24) as w:
            w.write(_frames(1)[0])
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_a_swallowed_ctrl_c_stops_the_next_frame(tmp_path):
    """A Ctrl-C that a library swallowed (only the flag of skinrender.interrupts is left) stops the writer."""
    import os
    import signal

    from skinrender import interrupts

    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    interrupts.install()
    try:
        for out in (tmp_path / "clip.mkv", tmp_path / "frames"):
            with pytest.raises(KeyboardInterrupt):
                with FrameWriter(out, fps=30, width=32, height=24) as w:
                    w.write(_frames(1)[0])
                    try:
                        os.kill(os.getpid(), signal.SIGINT)
                    except KeyboardInterrupt:
                        pass                       # swallowed
                    w.write(_frames(1)[0])
            interrupts.install()                   # clear the flag
        assert list(tmp_path.iterdir()) == []
    finally:
        interrupts.install()
        for s, h in old.items():
            signal.signal(s, h)


def test_a_frame_folder_replaces_only_skinrenders_folder(tmp_path):
    from skinrender.io.outputs import MANIFEST, owned_by_skinrender

    out = tmp_path / "frames"
    for overwrite in (False, True):
        with FrameWriter(out, fps=30, width=32, height=24, overwrite=overwrite) as w:
            w.write(_frames(1)[0])
            w.finish()
    assert owned_by_skinrender(out) and sorted(p.name for p in out.iterdir()) == [MANIFEST, "frame_00000.png"]
    (out / "notes.txt").write_text("mine")
    with pytest.raises(SkinrenderError, match="not written by skinrender"):
        with FrameWriter(out, fps=30, width=32, height=24, overwrite=True) as w:
            w.write(_frames(1)[0])
            w.finish()
    assert (out / "notes.txt").read_text() == "mine" and sorted(p.name for p in tmp_path.iterdir()) == ["frames"]


def test_bad_inputs(tmp_path):
    with pytest.raises(SkinrenderError, match="does not exist"):
        open_source(tmp_path / "missing.png")
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"not an image")
    with pytest.raises(SkinrenderError, match="is not a readable image"):
        open_source(junk)
    grey = tmp_path / "grey.png"
    iio.imwrite(grey, np.full((32, 32), 128, np.uint8))
    with pytest.raises(SkinrenderError, match="greyscale"):
        open_source(grey)
    rgba = tmp_path / "rgba.png"
    iio.imwrite(rgba, np.full((32, 32, 4), 128, np.uint8))
    with pytest.raises(SkinrenderError, match="alpha"):
        open_source(rgba)
    with pytest.raises(SkinrenderError, match="unknown type"):
        open_source(junk.with_suffix(".xyz").write_bytes(b"x") and junk.with_suffix(".xyz"))
    with pytest.raises(SkinrenderError, match="unknown video type"):
        FrameWriter(tmp_path / "out.xyz", fps=30, width=32, height=24)


def _clip(path, n, fps=30):
    with FrameWriter(path, fps=fps, width=32, height=24) as w:
        for f in _frames(n):
            w.write(f)
        w.finish()
    return path


def test_truncated_video_is_refused_unless_accepted(tmp_path):
    whole = _clip(tmp_path / "whole.mkv", 60)
    src = open_source(whole)
    assert src.n_frames == 60 and src.meta["claimed_frames"] == 60
    data = whole.read_bytes()
    cut = tmp_path / "cut.mkv"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(SkinrenderError, match=r"has \d+ decodable frames of 60 claimed.*--accept-short"):
        open_source(cut)
    with pytest.raises(SkinrenderError, match="claimed .*; re-encode it$"):
        open_source(cut, short_hint="re-encode it")
    with pytest.warns(UserWarning, match="--accept-short"):
        short = open_source(cut, accept_short=True)
    assert 0 < short.n_frames < 60 and short.meta["claimed_frames"] == 60
    assert len(list(short.frames())) == short.n_frames


@pytest.mark.parametrize("suffix, fps, n", [(".mkv", 25, 30), (".mkv", 29.97, 100), (".mp4", 10, 7), (".avi", 30, 9),
                                            (".mkv", 24, 1)])
def test_complete_videos_match_their_claim(tmp_path, suffix, fps, n):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LossWarning)
        src = open_source(_clip(tmp_path / f"c{suffix}", n, fps))
    assert src.n_frames == n and abs(src.meta["claimed_frames"] - n) <= 1


def test_corrupted_video_is_one_line(tmp_path):
    rng = np.random.default_rng(3)
    whole = tmp_path / "whole.mkv"
    with FrameWriter(whole, fps=30, width=32, height=24) as w:
        for _ in range(30):                                   # noise: large packets, CRC-checked FFV1 slices
            w.write(rng.uniform(10, 240, (24, 32, 3)).astype(np.float32))
        w.finish()
    data = bytearray(whole.read_bytes())
    for i in range(len(data) // 2, len(data) - 64, 97):       # damage the second half's packets
        data[i] ^= 0xFF
    bad = tmp_path / "bad.mkv"
    bad.write_bytes(bytes(data))
    with pytest.warns(UserWarning, match="decodable frames"), pytest.raises(SkinrenderError) as info:
        list(open_source(bad, accept_short=True).frames())
    assert "cannot be decoded after frame" in str(info.value) and "\n" not in str(info.value)
