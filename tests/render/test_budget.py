"""Size before work: skinrender.render.budget estimates a sequence's memory and refuses what cannot fit."""

import pytest

from skinrender.errors import SkinrenderError
from skinrender.render import budget as B


def test_estimate_adds_film_aovs_frames_and_samples():
    per_pixel = B.FILM_BYTES_PER_PIXEL + B.AOV_BYTES_PER_PIXEL + B.FRAME_BYTES_PER_PIXEL
    assert B.sequence_bytes(10, 20, 4, n_anchors=0) == 200 * per_pixel + 200 * 4 * B.BYTES_PER_SAMPLE
    assert B.sequence_bytes(10, 20, 4, n_anchors=2) - B.sequence_bytes(10, 20, 4, n_anchors=0) == \
        2 * 200 * B.ANCHOR_BYTES_PER_PIXEL
    assert B.sequence_bytes(20, 20, 4) > B.sequence_bytes(10, 20, 4) > B.sequence_bytes(10, 20, 1)


def test_refused_above_the_available_memory():
    need = B.sequence_bytes(64, 48, 16)
    assert B.check_sequence_size(64, 48, 16, available=need) == need
    with pytest.raises(SkinrenderError, match="memory"):
        B.check_sequence_size(64, 48, 16, available=need - 1)
    with pytest.raises(SkinrenderError, match="memory.*--resolution"):
        B.check_sequence_size(99999, 99999, 2)                # ~3.7 TB: no machine here has it


def test_refused_above_one_mitsuba_pass():
    with pytest.raises(SkinrenderError, match="2\\^32"):
        B.check_sequence_size(4096, 4096, 512, available=1 << 62)


def test_available_memory_is_read():
    have = B.available_memory_bytes()
    assert have is None or have > 0
