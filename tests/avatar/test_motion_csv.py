"""Pose CSVs are read strictly, row by row (issue 21: a short row was zero-filled and extra values dropped without a
word): every defect is one SkinrenderError naming the row and its line."""

from __future__ import annotations

import numpy as np
import pytest

from skinrender.avatar.motion import MAX_CSV_BYTES, pose_table
from skinrender.errors import SkinrenderError

T3 = np.arange(3) / 30.0


def _table(tmp_path, text: str | bytes, frames: int = 3):
    p = tmp_path / "head.csv"
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    return pose_table(p, np.arange(frames) / 30.0)


@pytest.mark.parametrize("text, match", [
    ("yaw_deg,pitch_deg\n1,2\n3\n5,6\n", r"row 2 \(line 3\) has 1 values, but the header has 2 columns"),
    ("yaw_deg,pitch_deg\n1,2\n3,4,9\n5,6\n", r"row 2 \(line 3\) has 3 values"),
    ("yaw_deg,pitch_deg\n1,2\n3,\n5,6\n", r"row 2 \(line 3\), column pitch_deg: '' is not a finite number"),
    ("yaw_deg,pitch_deg\n1,2\n,,\n5,6\n", r"row 2 \(line 3\) has 3 values"),
    ("yaw_deg\n1\nnan\n3\n", r"row 2 \(line 3\), column yaw_deg: 'nan' is not a finite number"),
    ("yaw_deg\n1\n2\ninf\n", r"row 3 \(line 4\), column yaw_deg: 'inf'"),
    ("yaw_deg\n1\n2\n0x3\n", r"row 3 \(line 4\), column yaw_deg: '0x3'"),
    ("frame,yaw_deg\n0,1\n2,2\n3,3\n", r"row 2 \(line 3\): frame 2 after 0; frame must count up by one"),
    ("frame,yaw_deg\n0,1\n1.5,2\n2,3\n", r"row 2 \(line 3\): frame 1.5 is not a whole number"),
    ("t_s,yaw_deg\n0,1\n0.1,2\n0.1,3\n", r"row 3 \(line 4\): t_s 0.1 after 0.1; t_s must increase"),
    ("yaw_deg,yaw_deg\n1,1\n2,2\n3,3\n", "more than once"),
    ("frame,t_s\n0,0\n1,0.1\n2,0.2\n", "no pose column"),
    ("yaw_deg,\n1,\n2,\n3,\n", r"unknown column\(s\) \[''\]"),
    ("yaw_deg\n", "a header but no rows"),
    ("\n\n", "no rows"),
    ('yaw_deg\n"1\n2\n3\n', "1 rows for 3 frames"),      # an unclosed quote swallows the rest
    (b"yaw_deg\n1\n\xff\xfe\n3\n", "not a UTF-8 text file"),
    (b"yaw_deg\n1\n\x002\n3\n", "not a UTF-8 text file"),
])
def test_a_defective_row_is_refused_naming_it(tmp_path, text, match):
    with pytest.raises(SkinrenderError, match=match) as e:
        _table(tmp_path, text)
    assert "\n" not in str(e.value)


def test_a_well_formed_file_with_blank_lines_a_bom_and_spaces_is_read(tmp_path):
    text = "\ufeffframe, t_s ,yaw_deg,tz_m\r\n\r\n0,0,1.5,0\r\n1, 0.0333 ,2.5,0.01\r\n\r\n2,0.0667,3.5,0.02\r\n"
    table = _table(tmp_path, text)
    assert table["yaw_deg"].tolist() == [1.5, 2.5, 3.5] and table["tz_m"].tolist() == [0, 0.01, 0.02]
    assert table["roll_deg"].tolist() == [0, 0, 0]


def test_frames_may_start_at_one(tmp_path):
    assert _table(tmp_path, "frame,yaw_deg\n1,1\n2,2\n3,3\n")["yaw_deg"].tolist() == [1, 2, 3]


def test_a_file_larger_than_the_cap_is_refused_before_it_is_parsed(tmp_path):
    p = tmp_path / "big.csv"
    with p.open("wb") as fh:
        fh.truncate(MAX_CSV_BYTES + 1)
    with pytest.raises(SkinrenderError, match="larger than 64 MiB"):
        pose_table(p, T3)
