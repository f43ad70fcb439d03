"""The output policy (skinrender.io.outputs): checks before work, --overwrite only of skinrender's own outputs, one
writer at a time, no debris of killed runs."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from skinrender.errors import SkinrenderError
from skinrender.io.atomic import temporary_folder_name, temporary_name
from skinrender.io.outputs import (MANIFEST, REGISTRY, check_replaceable, clean_stale_partials, folder_files,
                                   forget_output, is_partial_name, manifest_files, output_lock, owned_by_skinrender,
                                   prepare_output, record_files, record_output)

DEAD_PID = 999_999_999          # above any Linux pid_max (at most 2^22)


def _rec(content: bytes) -> dict:
    """The record of a file with ``content`` (skinrender.io.outputs.file_record)."""
    return {"size": len(content), "sha256": hashlib.sha256(content).hexdigest()}


@pytest.fixture
def in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


# --------------------------------------------------------------------------- rule 1: check before work

@pytest.mark.parametrize("name", [".", "..", "", "sub/.."])
def test_the_working_folder_and_its_parents_are_never_outputs(in_tmp, name):
    (in_tmp / "sub").mkdir()
    with pytest.raises(SkinrenderError, match="folder"):
        prepare_output(name, overwrite=True)


def test_an_ancestor_of_the_working_folder_is_refused(in_tmp, monkeypatch):
    (in_tmp / "a" / "b").mkdir(parents=True)
    monkeypatch.chdir(in_tmp / "a" / "b")
    with pytest.raises(SkinrenderError, match="working folder or one of its parents"):
        prepare_output(in_tmp / "a", overwrite=True)


def test_parent_must_exist_and_be_a_folder(in_tmp):
    (in_tmp / "a_file").write_text("x")
    with pytest.raises(SkinrenderError, match="'a_file' is a file, not a folder"):
        prepare_output("a_file/clip.mkv")
    with pytest.raises(SkinrenderError, match="does not exist; create it first"):
        prepare_output("missing/sub/clip.mkv")
    assert sorted(p.name for p in in_tmp.iterdir()) == ["a_file"]      # no folder was created


def test_an_output_may_not_be_or_contain_an_input(in_tmp):
    (in_tmp / "mydir").mkdir()
    (in_tmp / "mydir" / "photo.png").write_bytes(b"x")
    with pytest.raises(SkinrenderError, match="would overwrite the input"):
        prepare_output("mydir/photo.png", overwrite=True, inputs=["mydir/photo.png"])
    with pytest.raises(SkinrenderError, match="would overwrite the input"):
        prepare_output("mydir", overwrite=True, inputs=[in_tmp / "mydir" / "photo.png"])
    assert prepare_output("other", inputs=["mydir/photo.png"]) == Path("other")


def test_existing_outputs_need_overwrite_and_must_be_skinrenders(in_tmp):
    (in_tmp / "clip.mkv").write_bytes(b"precious")
    with pytest.raises(SkinrenderError, match="already exists; choose another name or pass --overwrite"):
        prepare_output("clip.mkv")
    with pytest.raises(SkinrenderError, match="not written by skinrender"):
        prepare_output("clip.mkv", overwrite=True)
    record_output(in_tmp / "clip.mkv")
    assert prepare_output("clip.mkv", overwrite=True) == Path("clip.mkv")
    assert prepare_output("clip.mkv", existing_ok=True) == Path("clip.mkv")    # the caller judges it
    with pytest.raises(SkinrenderError, match="already exists"):
        check_replaceable(in_tmp / "clip.mkv", overwrite=False)


# --------------------------------------------------------------------------- rule 2: records

def test_a_file_output_is_skinrenders_until_it_changes(tmp_path):
    f = tmp_path / "clip.mkv"
    f.write_bytes(b"12345")
    assert not owned_by_skinrender(f)
    record_output(f)
    assert owned_by_skinrender(f) and (tmp_path / REGISTRY).is_file()
    f.write_bytes(b"123456")                                       # resized by someone else
    assert not owned_by_skinrender(f)
    record_output(f)
    forget_output(f)
    assert not owned_by_skinrender(f)
    link = tmp_path / "link.mkv"
    link.symlink_to(f)
    record_output(f)
    assert owned_by_skinrender(f) and not owned_by_skinrender(link)  # a link is never skinrender's
    assert not owned_by_skinrender(tmp_path / "missing.mkv")


def test_the_registry_forgets_files_that_are_gone(tmp_path):
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    a.write_bytes(b"a")
    b.write_bytes(b"b")
    record_output(a)
    a.unlink()
    record_output(b)
    import json

    assert json.loads((tmp_path / REGISTRY).read_text())["files"] == {"b.png": _rec(b"b")}


def test_a_corrupt_registry_or_manifest_owns_nothing(tmp_path):
    f = tmp_path / "x.png"
    f.write_bytes(b"x")
    (tmp_path / REGISTRY).write_text('{"files": [1, 2]}')
    assert not owned_by_skinrender(f)
    d = tmp_path / "d"
    d.mkdir()
    (d / "frame.png").write_bytes(b"x")
    (d / MANIFEST).write_text("{not json")
    assert not owned_by_skinrender(d) and manifest_files(d) is None


def test_a_folder_output_is_skinrenders_until_a_file_is_added_removed_or_resized(tmp_path):
    d = tmp_path / "frames"
    (d / "sub").mkdir(parents=True)
    (d / "a.png").write_bytes(b"aa")
    (d / "sub" / "b.png").write_bytes(b"b")
    assert not owned_by_skinrender(d)
    record_output(d)
    assert owned_by_skinrender(d) and manifest_files(d) == {"a.png": _rec(b"aa"), "sub/b.png": _rec(b"b")}
    (d / f".a.part-{DEAD_PID}-0badcafe.png").write_bytes(b"debris")   # temporaries are not content
    assert owned_by_skinrender(d)
    (d / "notes.txt").write_text("mine")
    assert not owned_by_skinrender(d)
    (d / "notes.txt").unlink()
    (d / "a.png").write_bytes(b"a")
    assert not owned_by_skinrender(d)
    record_output(d)
    (d / "sub" / "b.png").unlink()
    assert not owned_by_skinrender(d)
    record_output(d)
    (d / "outside").symlink_to(tmp_path)                            # a link to a folder counts, unfollowed
    assert "outside" in folder_files(d) and not owned_by_skinrender(d)
    empty = tmp_path / "empty"
    empty.mkdir()
    record_output(empty)
    assert not owned_by_skinrender(empty)                           # nothing recorded: nothing to own


def test_record_files_adds_to_the_manifest_piece_by_piece(tmp_path):
    (tmp_path / "a.exr").write_bytes(b"aaa")
    record_files(tmp_path, ["a.exr", "not_there.exr"])
    assert manifest_files(tmp_path) == {"a.exr": _rec(b"aaa")}
    (tmp_path / "b.exr").write_bytes(b"b")
    (tmp_path / "user.txt").write_text("not listed")
    record_files(tmp_path, ["b.exr"])
    assert manifest_files(tmp_path) == {"a.exr": _rec(b"aaa"), "b.exr": _rec(b"b")}
    (tmp_path / "a.exr").unlink()
    record_files(tmp_path, [])
    assert manifest_files(tmp_path) == {"b.exr": _rec(b"b")}


# --------------------------------------------------------------------------- rule 4: no debris

def test_temporary_names_are_the_ones_clean_stale_partials_parses(tmp_path):
    for p in (temporary_name(tmp_path / "clip.mkv"), temporary_folder_name(tmp_path / "frames"),
              temporary_folder_name(tmp_path / "frames", "old")):
        assert is_partial_name(p.name) and f"-{os.getpid()}-" in p.name
    assert not is_partial_name("clip.mkv") and not is_partial_name(".clip.part-deadbeef.mkv")


def test_stale_partials_of_dead_writers_are_removed(tmp_path):
    dead_file = tmp_path / f".clip.part-{DEAD_PID}-deadbeef.mkv"
    dead_side = tmp_path / f".clip.part-{DEAD_PID}-0badcafe.json"
    dead_dir = tmp_path / f".frames.old-{DEAD_PID}-deadbeef"
    mine = tmp_path / f".clip.part-{os.getpid()}-feedface.mkv"     # a live writer (this process)
    other = tmp_path / f".other.part-{DEAD_PID}-deadbeef.mkv"       # another output's
    for p in (dead_file, dead_side, mine, other):
        p.write_bytes(b"x")
    dead_dir.mkdir()
    (dead_dir / "frame_00000.png").write_bytes(b"x")
    assert sorted(clean_stale_partials(tmp_path / "clip.mkv")) == sorted([dead_file, dead_side])
    assert clean_stale_partials(tmp_path / "frames") == [dead_dir]
    assert mine.exists() and other.exists() and not dead_dir.exists()
    assert clean_stale_partials(tmp_path / "missing" / "clip.mkv") == []
    prepare_output(tmp_path / "other.mkv")                           # prepare_output cleans too
    assert not other.exists()


# --------------------------------------------------------------------------- rule 3: one writer at a time

HOLD = textwrap.dedent("""
    import sys, time
    from skinrender.io.outputs import output_lock
    with output_lock(sys.argv[1]):
        print("held", flush=True)
        time.sleep(60)
""")


def test_a_second_writer_fails_at_once_and_the_lock_goes_away(tmp_path):
    target = tmp_path / "clip"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(target)], stdout=subprocess.PIPE, text=True, env=env)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(SkinrenderError, match=rf"in use by another skinrender run \(pid {holder.pid}\)"):
            with output_lock(target):
                pass
    finally:
        holder.kill()
        holder.wait()
    with output_lock(target) as lock:                 # a killed holder's lock is free again
        assert lock.exists()
        with output_lock(target):                     # nested in one process: the same lock
            pass
        assert lock.exists()
    assert list(tmp_path.iterdir()) == []


def test_a_lock_needs_a_folder(tmp_path):
    with pytest.raises(SkinrenderError, match="cannot create a lock"):
        with output_lock(tmp_path / "missing" / "clip.mkv"):
            pass
