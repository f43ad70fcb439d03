"""Atomic outputs (skinrender.io.atomic): temporary names with the writer's pid, folders that replace only
skinrender's own folders and carry their manifest, nothing left behind on errors."""

from __future__ import annotations

import os

import pytest

from skinrender.errors import SkinrenderError
from skinrender.io.atomic import atomic_dir, atomic_path, commit_dir, temporary_folder_name, temporary_name
from skinrender.io.outputs import MANIFEST, file_record, manifest_files, owned_by_skinrender


def test_temporary_names_carry_the_pid_and_keep_the_suffix(tmp_path):
    t = temporary_name(tmp_path / "clip.mkv")
    assert t.parent == tmp_path and t.suffix == ".mkv" and t.name.startswith(f".clip.part-{os.getpid()}-")
    assert temporary_name(tmp_path / "clip.mkv") != t
    d = temporary_folder_name(tmp_path / "v1.0")
    assert d.name.startswith(f".v1.0.part-{os.getpid()}-") and len(d.name.rsplit("-", 1)[1]) == 8
    with pytest.raises(ValueError):
        temporary_folder_name(tmp_path / "x", "tmp")


def test_atomic_path_leaves_nothing_on_error(tmp_path):
    with pytest.raises(RuntimeError, match="boom"):
        with atomic_path(tmp_path / "a.txt") as tmp:
            tmp.write_text("half")
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_atomic_dir_writes_the_manifest_before_the_folder_appears(tmp_path):
    out = tmp_path / "report"
    with atomic_dir(out) as tmp:
        (tmp / "table.json").write_text("{}")
        assert not out.exists()
    assert manifest_files(out) == {"table.json": file_record(out / "table.json")} and owned_by_skinrender(out)
    assert manifest_files(out)["table.json"]["size"] == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]


def test_atomic_dir_refuses_a_folder_skinrender_did_not_write_before_any_work(tmp_path):
    mine = tmp_path / "mydir"
    mine.mkdir()
    (mine / "notes.txt").write_text("my own notes")
    with pytest.raises(SkinrenderError, match="already exists"):
        with atomic_dir(mine):
            pytest.fail("the work started")
    with pytest.raises(SkinrenderError, match="not written by skinrender"):
        with atomic_dir(mine, overwrite=True):
            pytest.fail("the work started")
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mydir"]


def test_atomic_dir_replaces_skinrenders_own_folder(tmp_path):
    out = tmp_path / "report"
    with atomic_dir(out) as tmp:
        (tmp / "a.txt").write_text("first")
    with atomic_dir(out, overwrite=True) as tmp:
        (tmp / "b.txt").write_text("second")
    assert sorted(p.name for p in out.iterdir()) == [MANIFEST, "b.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]        # the old folder is gone


def test_commit_checks_again_at_the_end(tmp_path):
    out = tmp_path / "report"
    with pytest.raises(SkinrenderError, match="not written by skinrender"):
        with atomic_dir(out, overwrite=True) as tmp:
            (tmp / "a.txt").write_text("mine")
            out.mkdir()                                     # someone made it while the work ran
            (out / "theirs.txt").write_text("theirs")
    assert sorted(p.name for p in out.iterdir()) == ["theirs.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]        # the temporary folder is gone
    tmp = temporary_folder_name(tmp_path / "frames")
    tmp.mkdir()
    (tmp / "frame_00000.png").write_bytes(b"x")
    assert commit_dir(tmp, tmp_path / "frames") == tmp_path / "frames" and owned_by_skinrender(tmp_path / "frames")
