"""Reading a user's small text file (a manifest, a motion CSV) with a size cap, before any parsing.

:func:`read_capped_text` reads at most ``max_bytes + 1`` bytes (a huge or endless file is never read whole), and
refuses a file over the cap, one that does not decode, and one holding NUL bytes (binary data that happens to
decode), each with the caller's own one-line message.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from skinrender.errors import SkinrenderError

__all__ = ["read_capped_text"]


def read_capped_text(path: Path, max_bytes: int, *, unreadable: Callable[[str], str], too_large: str, not_text: str,
                     encoding: str = "utf-8") -> str:
    """The text of ``path``; :class:`SkinrenderError` with ``unreadable(reason)`` (the operating system's words),
    ``too_large`` or ``not_text`` when it cannot be read, exceeds ``max_bytes`` or is not ``encoding`` text without
    NUL bytes."""
    try:
        with open(path, "rb") as fh:
            raw = fh.read(max_bytes + 1)
    except (OSError, ValueError) as exc:
        reason = getattr(exc, "strerror", None) or "bad path"
        raise SkinrenderError(unreadable(reason)) from None
    if len(raw) > max_bytes:
        raise SkinrenderError(too_large)
    try:
        text = raw.decode(encoding)
    except UnicodeDecodeError:
        raise SkinrenderError(not_text) from None
    if "\0" in text:
        raise SkinrenderError(not_text)
    return text
