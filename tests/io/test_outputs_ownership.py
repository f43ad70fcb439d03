"""Ownership and locks by identity (issue 21): ``--overwrite`` judges "changed since" by content hash, not size, and
the one-writer lock is keyed on the output's real path, so a symbolic link cannot bypass it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from skinrender.errors import SkinrenderError
from skinrender.io.outputs import (MANIFEST, REGISTRY, check_replaceable, file_record, manifest_files, output_lock,
                                   owned_by_skinrender, prepare_output, record_files, record_output, why_not_owned)

REPO = Path(__file__).resolve().parents[2]


# --------------------------------------------------------------------------- content hashes

def test_a_file_edited_to_the_same_length_is_not_skinrenders(tmp_path):
    f = tmp_path / "clip.mkv"
    f.write_bytes(b"skinrender wrote this")
    record_output(f)
    assert owned_by_skinrender(f)
    f.write_bytes(b"the user changed this")                      # same length, other content
    assert f.stat().st_size == len(b"skinrender wrote this")
    assert why_not_owned(f) == "it was changed since"
    with pytest.raises(SkinrenderError, match="not written by skinrender or was changed since"):
        prepare_output(f, overwrite=True)
    assert f.read_bytes() == b"the user changed this"


def test_a_folder_with_a_file_edited_to_the_same_length_is_not_skinrenders(tmp_path):
    d = tmp_path / "frames"
    d.mkdir()
    (d / "frame_00000.png").write_bytes(b"\x00" * 64)
    record_output(d)
    assert owned_by_skinrender(d)
    (d / "frame_00000.png").write_bytes(b"\x01" * 64)
    assert "changed since" in why_not_owned(d)
    with pytest.raises(SkinrenderError, match="changed since"):
        check_replaceable(d, overwrite=True)


def test_records_hold_size_and_sha256(tmp_path):
    import hashlib

    (tmp_path / "a.exr").write_bytes(b"abc")
    record_files(tmp_path, ["a.exr"])
    entry = json.loads((tmp_path / MANIFEST).read_text())["files"]["a.exr"]
    assert entry == {"size": 3, "sha256": hashlib.sha256(b"abc").hexdigest()} == file_record(tmp_path / "a.exr")


def test_record_files_rehashes_a_file_rewritten_under_its_name(tmp_path):
    """The per-process hash cache (for sequences recorded frame by frame) never outlives a rewrite."""
    f = tmp_path / "frame_00000.exr"
    f.write_bytes(b"first")
    record_files(tmp_path, [f.name])
    tmp = tmp_path / ".new"
    tmp.write_bytes(b"other")                                   # skinrender's way: a new file renamed into place
    os.replace(tmp, f)
    record_files(tmp_path, [f.name])
    assert manifest_files(tmp_path)[f.name] == file_record(f) and owned_by_skinrender(tmp_path)


@pytest.mark.parametrize("old", [{"clip.mkv": 5}, {"clip.mkv": {"size": 5}}, {"clip.mkv": {"size": 5, "sha256": "x"}}])
def test_old_size_only_registries_are_unverifiable_and_refused(tmp_path, old):
    """The safe reading of records from before content hashes: they cannot rule out an edit, so they own nothing."""
    f = tmp_path / "clip.mkv"
    f.write_bytes(b"12345")
    (tmp_path / REGISTRY).write_text(json.dumps({"writer": "skinrender", "files": old}))
    assert not owned_by_skinrender(f)
    with pytest.raises(SkinrenderError, match="without content hashes"):
        prepare_output(f, overwrite=True)
    assert f.read_bytes() == b"12345"


def test_old_size_only_manifests_are_unverifiable_and_refused(tmp_path):
    d = tmp_path / "frames"
    d.mkdir()
    (d / "frame_00000.png").write_bytes(b"12345")
    (d / MANIFEST).write_text(json.dumps({"writer": "skinrender", "files": {"frame_00000.png": 5}}))
    assert manifest_files(d) == {}                               # an old entry vouches for nothing
    with pytest.raises(SkinrenderError, match="without content hashes"):
        check_replaceable(d, overwrite=True)
    record_files(d, [])                                          # recording again drops the old entry
    assert json.loads((d / MANIFEST).read_text())["files"] == {}


# --------------------------------------------------------------------------- locks on the real path

HOLD = textwrap.dedent("""
    import sys, time
    from skinrender.io.outputs import output_lock
    with output_lock(sys.argv[1]):
        print("held", flush=True)
        time.sleep(60)
""")


@pytest.fixture
def holder(tmp_path):
    """A process holding the lock on ``tmp_path / "real" / "clip"``."""
    (tmp_path / "real").mkdir()
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-c", HOLD, str(tmp_path / "real" / "clip")], stdout=subprocess.PIPE,
                            text=True, env=env)
    try:
        assert proc.stdout.readline().strip() == "held"
        yield proc
    finally:
        proc.kill()
        proc.wait()


def test_a_link_to_an_output_in_use_is_refused(tmp_path, holder):
    (tmp_path / "link").symlink_to(tmp_path / "real" / "clip")     # a dangling link: the output is being written
    with pytest.raises(SkinrenderError, match=rf"in use by another skinrender run \(pid {holder.pid}\)"):
        with output_lock(tmp_path / "link"):
            pass


def test_a_linked_folder_to_an_output_in_use_is_refused(tmp_path, holder):
    (tmp_path / "alias").symlink_to(tmp_path / "real", target_is_directory=True)
    with pytest.raises(SkinrenderError, match="in use by another skinrender run"):
        with output_lock(tmp_path / "alias" / "clip"):
            pass


def test_one_process_taking_the_lock_under_two_names_nests(tmp_path):
    (tmp_path / "clip").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "clip")
    with output_lock(tmp_path / "clip") as lock:
        with output_lock(tmp_path / "link") as again:
            assert again == lock
        assert lock.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["clip", "link"]


# --------------------------------------------------------------------------- through the command

def _cli(args, cwd):
    env = {k: v for k, v in os.environ.items() if k != "SKINRENDER_DEBUG"}
    env["PYTHONPATH"] = str(REPO)
    return subprocess.run([sys.executable, "-m", "skinrender.cli.main", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


@pytest.mark.slow
def test_overwrite_refuses_an_output_edited_to_the_same_length(tmp_path):
    import imageio.v3 as iio
    import numpy as np

    iio.imwrite(tmp_path / "photo.png", np.full((16, 16, 3), 120, np.uint8))
    args = ["perfusion", "photo.png", "-o", "m.png", "--method", "uniform"]
    assert _cli(args, tmp_path).returncode == 0
    data = bytearray((tmp_path / "m.png").read_bytes())
    data[-5] ^= 0xFF                                             # one byte of the PNG's end chunk: the same length
    (tmp_path / "m.png").write_bytes(bytes(data))
    r = _cli([*args, "--overwrite"], tmp_path)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "changed since" in lines[0], r.stderr
    assert (tmp_path / "m.png").read_bytes() == bytes(data)


def test_a_folder_that_differs_in_names_or_sizes_is_judged_without_hashing(tmp_path, monkeypatch):
    """Hashing is for what a listing cannot tell apart: a file added or resized is found at once, however large."""
    from skinrender.io import outputs

    d = tmp_path / "frames"
    d.mkdir()
    (d / "frame_00000.png").write_bytes(b"x" * 10)
    record_output(d)
    (d / "big.mkv").write_bytes(b"y" * 1000)                      # the user's large file

    def no_hashing(*args):
        raise AssertionError("hashed a file")

    monkeypatch.setattr(outputs, "_digest", no_hashing)
    assert why_not_owned(d) == "files were added, removed or changed since"
    (d / "big.mkv").unlink()
    (d / "frame_00000.png").write_bytes(b"x" * 11)
    assert why_not_owned(d) == "files were added, removed or changed since"
