"""The one output policy of every command: what may be written where, and what ``--overwrite`` may replace.

Rules (the README's "Promises"):

1. **Check before work.** :func:`prepare_output` runs before any long work: the parent folder must exist, be a folder
   and be writable (``access(2)``, which changes nothing); ``.``, ``..`` and the working folder's ancestors are never
   outputs; an output may not be, or contain, one of the command's inputs.
2. **Overwrite only what skinrender wrote.** Every completed output is recorded (:func:`record_output`): a folder
   output carries :data:`MANIFEST` listing the files skinrender wrote into it, each with its size and SHA-256 content
   hash; a file output is listed the same way in :data:`REGISTRY` of its folder. ``--overwrite`` replaces an existing
   output only if that record says skinrender wrote it and nothing was added, removed or changed since (a change that
   keeps the length changes the hash); anything else is refused with a message, never emptied. A record from before
   content hashes (sizes only) cannot tell an edit that kept the length, so it counts as unverifiable: refused.
3. **One writer at a time.** :func:`output_lock` takes an exclusive ``flock`` on a lock file beside the output's real
   path (symbolic links resolved) for the whole run, so a second run on the same output, under any name, fails at
   once.
4. **No debris.** Temporary names carry the writer's process id (:func:`skinrender.io.atomic.temporary_name`); the
   next run on the same output removes those of processes that no longer exist (:func:`clean_stale_partials`).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import json
import os
import re
import shutil
import uuid
from pathlib import Path
from typing import Iterable, Iterator

from skinrender import interrupts
from skinrender.errors import SkinrenderError

__all__ = ["MANIFEST", "REGISTRY", "HASH", "prepare_output", "owned_by_skinrender", "why_not_owned", "file_record",
           "record_output", "forget_output",
           "output_lock", "clean_stale_partials", "check_not_an_input", "check_replaceable", "manifest_files",
           "record_files", "folder_files", "is_partial_name"]

#: Inside a folder output: the files skinrender wrote there.
MANIFEST = ".skinrender-output.json"
#: In the folder of file outputs: the files skinrender wrote there.
REGISTRY = ".skinrender-outputs.json"

#: Temporary names of :mod:`skinrender.io.atomic` (``.<stem>.part-<pid>-<8 hex>[suffix]``, ``.old-`` for a
#: replaced folder): the stem, and the process id that tells whether the writer still runs.
_PARTIAL = re.compile(r"^\.(?P<stem>.*)\.(?:part|old)-(?P<pid>\d+)-[0-9a-f]{8}")


def is_partial_name(name: str) -> bool:
    """Whether ``name`` is a temporary name of a skinrender writer (:func:`skinrender.io.atomic.temporary_name`).

    >>> is_partial_name(".clip.part-123-0badcafe.mkv"), is_partial_name("clip.mkv")
    (True, False)
    """
    return _PARTIAL.match(name) is not None


#: The content hash of the records (:func:`file_record`).
HASH = "sha256"

#: Content hashes this process computed, by (path, device, inode, size, mtime): :func:`record_files` is called
#: again and again on a growing folder (a sequence being rendered) and hashes only what is new or changed.
_DIGESTS: dict[tuple, str] = {}


def _digest(p: Path, st: os.stat_result, reuse: bool) -> str:
    key = (os.path.abspath(p), st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)
    if reuse and key in _DIGESTS:
        return _DIGESTS[key]
    with open(p, "rb") as fh:
        digest = hashlib.file_digest(fh, HASH).hexdigest()
    _DIGESTS[key] = digest
    return digest


def file_record(path: str | os.PathLike, *, reuse: bool = False) -> dict:
    """What the records say of one file: ``{"size": bytes, "sha256": hex digest}``; a symbolic link (never
    followed) is ``{"link": its target}``. ``reuse``: take this process's hash of a file whose device, inode, size
    and modification time are unchanged (for recording what skinrender just wrote, never for judging ownership)."""
    p = Path(path)
    st = p.lstat()
    if p.is_symlink():
        return {"link": os.readlink(p)}
    return {"size": st.st_size, HASH: _digest(p, st, reuse)}


def _is_record(entry) -> bool:
    """Whether ``entry`` is a record of :func:`file_record` (old records, sizes only, are not)."""
    if not isinstance(entry, dict):
        return False
    if set(entry) == {"link"}:
        return isinstance(entry["link"], str)
    digest = entry.get(HASH)
    return (set(entry) == {"size", HASH} and type(entry["size"]) is int and isinstance(digest, str)
            and re.fullmatch(r"[0-9a-f]{64}", digest) is not None)


def _walk(folder: Path) -> dict[str, Path]:
    """Relative path -> path of every file and symbolic link under ``folder`` (links are never followed), leaving
    out the manifest and skinrender's temporary files."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(folder):
        for name in filenames + [d for d in dirnames if os.path.islink(os.path.join(dirpath, d))]:
            p = Path(dirpath) / name
            if name != MANIFEST and not is_partial_name(name):
                out[p.relative_to(folder).as_posix()] = p
    return dict(sorted(out.items()))


def _snapshot(folder: Path, reuse: bool = False) -> dict[str, dict]:
    """Relative path -> :func:`file_record` of every file and symbolic link under ``folder`` (:func:`_walk`)."""
    return {rel: file_record(p, reuse=reuse) for rel, p in _walk(folder).items()}


def _same_listing(files: dict, folder: Path) -> bool:
    """Whether ``folder`` holds the names, kinds and sizes the records ``files`` list (no file is hashed: a
    folder that differs in these is told apart at once, however large its files)."""
    found = _walk(folder)
    if set(found) != set(files):
        return False
    return all(("link" in files[rel]) if p.is_symlink() else files[rel].get("size") == p.lstat().st_size
               for rel, p in found.items())


def _read_json(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_name(f".{path.stem}.part-{os.getpid()}-{uuid.uuid4().hex[:8]}{path.suffix}")
    try:
        tmp.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


#: Why an output is not skinrender's (:func:`why_not_owned`), for the refusal of ``--overwrite``.
_OLD_RECORD = ("its record is from a skinrender without content hashes (sizes only), so a change since cannot be "
               "ruled out")


def why_not_owned(target: str | os.PathLike) -> str | None:
    """None when ``target`` is an output skinrender completed and nobody changed since (module docstring, rule 2);
    otherwise why not, in words: records without content hashes are never trusted."""
    target = Path(target)
    if target.is_symlink():
        return "it is a symbolic link"
    if target.is_dir():
        raw = _read_json(target / MANIFEST)
        files = raw.get("files") if raw.get("writer") == "skinrender" else None
        if not isinstance(files, dict) or not files:
            return "it has no record of skinrender's"
        if not all(_is_record(v) for v in files.values()):
            return _OLD_RECORD
        same = _same_listing(files, target) and files == _snapshot(target)
        return None if same else "files were added, removed or changed since"
    if target.is_file():
        files = _read_json(target.parent / REGISTRY).get("files")
        entry = files.get(target.name) if isinstance(files, dict) else None
        if entry is None:
            return "it has no record of skinrender's"
        if not _is_record(entry):
            return _OLD_RECORD
        return None if entry == file_record(target) else "it was changed since"
    return "it is neither a file nor a folder"


def owned_by_skinrender(target: str | os.PathLike) -> bool:
    """Whether ``target`` is an output skinrender completed and nobody changed since (:func:`why_not_owned`)."""
    return why_not_owned(target) is None


def record_output(target: str | os.PathLike) -> None:
    """Record a completed output as skinrender's: a folder gets its :data:`MANIFEST` (call before its final
    rename, as :func:`skinrender.io.atomic.commit_dir` does), a file its entry in the folder's :data:`REGISTRY`
    (call after its final rename; entries of files that are gone are dropped)."""
    target = Path(target)
    if target.is_dir():
        _write_json(target / MANIFEST, {"writer": "skinrender", "files": _snapshot(target, reuse=True)})
    elif target.is_file():
        reg_path = target.parent / REGISTRY
        reg = _read_json(reg_path)
        files = reg.get("files", {}) if isinstance(reg.get("files"), dict) else {}
        files = {k: v for k, v in files.items() if _is_record(v) and (target.parent / str(k)).is_file()}
        files[target.name] = file_record(target, reuse=True)
        _write_json(reg_path, {"writer": "skinrender", "files": dict(sorted(files.items()))})


def folder_files(folder: str | os.PathLike) -> dict[str, dict]:
    """Relative path -> :func:`file_record` (size and content hash; a link's target) of every file and link in
    ``folder``, without the manifest and skinrender's temporary files: what :data:`MANIFEST` is compared with."""
    return _snapshot(Path(folder))


def manifest_files(folder: str | os.PathLike) -> dict[str, dict] | None:
    """The files (relative path -> :func:`file_record`) the :data:`MANIFEST` of ``folder`` lists, or None without
    a manifest that skinrender wrote. Entries of old manifests (sizes only, no content hash) are left out: they
    cannot vouch for a file."""
    manifest = _read_json(Path(folder) / MANIFEST)
    files = manifest.get("files")
    if manifest.get("writer") != "skinrender" or not isinstance(files, dict):
        return None
    return {k: v for k, v in files.items() if _is_record(v)}


def record_files(folder: str | os.PathLike, names: Iterable[str]) -> None:
    """Add ``names`` (relative paths of files skinrender just wrote into ``folder``) to its :data:`MANIFEST`,
    keeping the entries of files that still exist; for folders written piece by piece (resumable sequences)."""
    folder = Path(folder)
    files = {k: v for k, v in (manifest_files(folder) or {}).items() if (folder / k).is_file()}
    for name in names:
        p = folder / name
        if p.is_file():
            files[Path(name).as_posix()] = file_record(p, reuse=True)
    _write_json(folder / MANIFEST, {"writer": "skinrender", "files": dict(sorted(files.items()))})


def forget_output(target: str | os.PathLike) -> None:
    """Drop a file output from its folder's registry (it was removed)."""
    target = Path(target)
    reg_path = target.parent / REGISTRY
    reg = _read_json(reg_path)
    if isinstance(reg.get("files"), dict) and target.name in reg["files"]:
        del reg["files"][target.name]
        _write_json(reg_path, reg)


def check_not_an_input(target: Path, inputs: Iterable[str | os.PathLike]) -> None:
    """Refuse an output that is one of the inputs, or a folder that contains one."""
    t = target.resolve()
    for inp in inputs:
        i = Path(inp).resolve()
        if i == t or t in i.parents:
            raise SkinrenderError(f"output '{target}' would overwrite the input '{inp}'; choose another output name")


def _check_parent(target: Path) -> None:
    parent = target.parent
    if parent.exists() and not parent.is_dir():
        raise SkinrenderError(f"'{parent}' is a file, not a folder; give an output path inside a folder")
    if not parent.exists():
        raise SkinrenderError(f"the folder '{parent}' for output '{target}' does not exist; create it first")
    if not os.access(parent, os.W_OK | os.X_OK):   # access(2) also answers for read-only file systems (EROFS)
        raise SkinrenderError(f"cannot write into '{parent}' (no permission, or a read-only file system); "
                              "choose a writable folder")


def check_replaceable(target: str | os.PathLike, overwrite: bool, what: str = "output") -> None:
    """Refuse an existing ``target`` unless ``overwrite`` and :func:`owned_by_skinrender` (rule 2)."""
    target = Path(target)
    if not (target.exists() or target.is_symlink()):
        return
    if not overwrite:
        raise SkinrenderError(f"{what} '{target}' already exists; choose another name or pass --overwrite "
                              "to replace it")
    why = why_not_owned(target)
    if why is not None:
        raise SkinrenderError(f"{what} '{target}' exists and was not written by skinrender or was changed since "
                              f"({why}); --overwrite replaces only skinrender's own outputs, unchanged: choose "
                              "another name, or remove it yourself")


def prepare_output(target: str | os.PathLike, *, overwrite: bool = False, inputs: Iterable = (),
                   what: str = "output", existing_ok: bool = False) -> Path:
    """Check an output path before any work (module docstring, rules 1, 2 and 4); returns it as a Path.

    An existing output is refused unless ``overwrite`` and :func:`owned_by_skinrender`; with ``existing_ok`` the
    caller judges an existing one itself (a resumable sequence folder, :mod:`skinrender.render.sequence`).
    """
    target = Path(target)
    if str(target) in ("", ".", "..") or target.name in ("", ".", ".."):
        raise SkinrenderError(f"{what} '{target}' names a folder you are in; give a new folder name, e.g. -o clip_out")
    with contextlib.suppress(OSError):
        if target.resolve() in Path.cwd().resolve().parents or target.resolve() == Path.cwd().resolve():
            raise SkinrenderError(f"{what} '{target}' is the working folder or one of its parents; give a new name")
    _check_parent(target)
    check_not_an_input(target, inputs)
    clean_stale_partials(target)
    if not existing_ok:
        check_replaceable(target, overwrite, what)
    return target


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_stale_partials(target: str | os.PathLike) -> list[Path]:
    """Remove temporary files and folders of ``target`` left by runs whose process is gone; returns them."""
    target = Path(target)
    if not target.parent.is_dir():
        return []
    stem = target.stem if target.suffix else target.name
    removed = []
    for p in target.parent.iterdir():
        m = _PARTIAL.match(p.name)
        if not m or m["stem"] not in (stem, target.name) or int(m["pid"]) == os.getpid() or _pid_alive(int(m["pid"])):
            continue
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
        removed.append(p)
    return removed


#: Locks this process holds (lock path -> nesting depth): a command that calls another keeps one lock.
_HELD: dict[str, int] = {}


def _lock_fd(lock: Path, target: Path) -> int:
    """An open descriptor holding ``flock(LOCK_EX)`` on ``lock``; refuses at once when another process holds it.

    The lock file is removed when released, so a descriptor that won the lock on a file already unlinked (its
    inode is no longer the path's) tries again on the new file.
    """
    for _ in range(5):
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise SkinrenderError(f"cannot create a lock beside '{target}' ({exc.strerror}); choose a writable "
                                  "folder") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "another process"
            os.close(fd)
            if exc.errno not in (errno.EAGAIN, errno.EACCES):
                raise
            raise SkinrenderError(f"output '{target}' is in use by another skinrender run (pid {holder}); wait for "
                                  "it to finish or choose another output") from None
        try:
            same = os.stat(lock).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            os.ftruncate(fd, 0)
            os.pwrite(fd, str(os.getpid()).encode(), 0)
            return fd
        os.close(fd)
    raise SkinrenderError(f"output '{target}' is in use by other skinrender runs; wait for them to finish or "
                          "choose another output")


@contextlib.contextmanager
def output_lock(target: str | os.PathLike) -> Iterator[Path]:
    """Hold an exclusive lock on ``target`` for the duration (module docstring, rule 3).

    The lock is ``.<name>.skinrender-lock`` beside the real path of ``target`` (symbolic links in it resolved, so
    a link to an output in use is refused too), removed on release (also on Ctrl-C); taking it again in the same
    process (a command calling another) nests.
    """
    target = Path(target)
    real = Path(os.path.realpath(target))
    lock = real.parent / f".{real.name}.skinrender-lock"
    key = str(lock)
    if key in _HELD:
        _HELD[key] += 1
        try:
            yield lock
        finally:
            _HELD[key] -= 1
        return
    fd = _lock_fd(lock, target)
    _HELD[key] = 1
    try:
        yield lock
    finally:
        with interrupts.deferred():
            del _HELD[key]
            with contextlib.suppress(OSError):
                lock.unlink()
            os.close(fd)
