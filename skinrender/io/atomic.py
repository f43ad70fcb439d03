"""Atomic outputs: write to a temporary name beside the target, rename when complete.

A crash, an exception or Ctrl-C never leaves a half-written file or directory
under the name the user asked for.

>>> import tempfile, pathlib
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> with atomic_path(d / "a.txt") as tmp:
...     _ = tmp.write_text("done")
>>> (d / "a.txt").read_text()
'done'
>>> sorted(p.name for p in d.iterdir())
['a.txt']
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import uuid
from pathlib import Path
from typing import Any, Iterator

from skinrender.errors import SkinrenderError

__all__ = ["atomic_path", "atomic_dir", "check_output_path", "temporary_name", "write_json_atomic", "json_default"]


def temporary_name(target: Path) -> Path:
    """A hidden, unique name beside ``target`` to write it under until it is complete.

    ``.<stem>.part-<8 hex digits><suffix>`` in the same folder (so the final :func:`os.replace` is a rename on
    one file system); the suffix is kept so that writers that infer the format from it still work.

    >>> temporary_name(Path("out/clip.mkv")).name.startswith(".clip.part-"), temporary_name(Path("a.png")).suffix
    (True, '.png')
    """
    return target.with_name(f".{target.stem}.part-{uuid.uuid4().hex[:8]}{target.suffix}")


def check_output_path(path: str | os.PathLike, overwrite: bool = False) -> Path:
    """Refuse an existing output unless ``overwrite``; make sure its folder exists."""
    p = Path(path)
    if p.exists() and not overwrite:
        raise SkinrenderError(
            f"output '{p}' already exists; choose another name or pass --overwrite to replace it"
        )
    if not p.parent.exists():
        raise SkinrenderError(f"the folder '{p.parent}' for output '{p}' does not exist; create it first")
    return p


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary file path; on success rename it to ``target`` (replacing it)."""
    target = Path(target)
    tmp = temporary_name(target)
    try:
        yield tmp
        if not tmp.exists():
            raise RuntimeError(f"nothing was written for {target}")
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


@contextlib.contextmanager
def atomic_dir(target: str | os.PathLike, overwrite: bool = False) -> Iterator[Path]:
    """Yield a temporary directory; on success it replaces ``target``."""
    target = Path(target)
    tmp = target.with_name(f".{target.name}.part-{uuid.uuid4().hex[:8]}")
    tmp.mkdir(parents=False)
    try:
        yield tmp
        if target.exists():
            if not overwrite:
                raise SkinrenderError(f"output '{target}' already exists; pass --overwrite to replace it")
            old = target.with_name(f".{target.name}.old-{uuid.uuid4().hex[:8]}")
            os.replace(target, old)
            os.replace(tmp, target)
            if old.is_dir():
                shutil.rmtree(old)
            else:
                old.unlink()
        else:
            os.replace(tmp, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def write_json_atomic(path: str | os.PathLike, obj: Any) -> Path:
    """Write ``obj`` as indented JSON, atomically."""
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2, sort_keys=False, default=json_default) + "\n")
    return path


def json_default(o: Any) -> Any:
    """``json.dumps(default=...)`` hook for numpy scalars and arrays and paths."""
    import numpy as np

    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):  # numpy floats, ints and bools
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
