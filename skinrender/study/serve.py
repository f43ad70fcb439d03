"""``skinrender study serve STUDY/``: the survey on a local web server, and the answers it receives saved.

Python's ``http.server`` (``ThreadingHTTPServer`` with ``SimpleHTTPRequestHandler``, the standard library's
documentation) serves ``STUDY/site/`` and nothing above it (``private/`` is never served).  A ``POST /results`` whose
body is a results CSV (:mod:`skinrender.study.results`) of this study is checked and written atomically
(:func:`skinrender.io.atomic.atomic_path`) to ``STUDY/results/<participant_id>.csv`` (``-2``, ``-3``, ... when that
name is taken: nothing is ever overwritten).  The server binds to 127.0.0.1 unless ``--host`` says otherwise.
"""

from __future__ import annotations

import errno
import functools
import json
import re
import socket
import threading
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

from skinrender.errors import SkinrenderError
from skinrender.io.atomic import atomic_path
from skinrender.study.results import MAX_RESULTS_BYTES, parse_results

__all__ = ["StudyServer", "make_server", "save_results", "study_site"]

#: Characters a participant id keeps in a results file name (others become ``_``).
_SAFE = re.compile(r"[^A-Za-z0-9_-]")
_SAVE_LOCK = threading.Lock()


def study_site(study_dir) -> tuple[Path, dict]:
    """The ``site/`` folder of a built study and its ``trials.json``; a one-line error if it is not one."""
    study = Path(study_dir)
    trials = study / "site" / "trials.json"
    if not trials.is_file():
        raise SkinrenderError(f"'{study}' is not a study folder (no site/trials.json); build one with "
                              "'skinrender study build FACES... -o STUDY'")
    try:
        public = json.loads(trials.read_text())
        public["study_id"], public["lists"]
    except (ValueError, KeyError, TypeError):
        raise SkinrenderError(f"'{trials}' is not a study's trial list; rebuild the study") from None
    return study / "site", public


def save_results(study_dir, text: str, study_id: str) -> Path:
    """Check ``text`` as a results CSV of study ``study_id`` and write it under ``STUDY/results/``; returns the path."""
    rows = parse_results(text, "the POSTed results")
    ids = {r["study_id"] for r in rows}
    if ids != {study_id}:
        raise SkinrenderError(f"the POSTed results belong to study {', '.join(sorted(ids))}, not {study_id}")
    pid = _SAFE.sub("_", rows[0]["participant_id"])[:64] or "participant"
    folder = Path(study_dir) / "results"
    with _SAVE_LOCK:                          # two uploads of one participant never pick the same name
        folder.mkdir(exist_ok=True)
        n, target = 1, folder / f"{pid}.csv"
        while target.exists():
            n += 1
            target = folder / f"{pid}-{n}.csv"
        with atomic_path(target) as tmp:
            tmp.write_text(text, encoding="utf-8")
    return target


class _Handler(SimpleHTTPRequestHandler):
    """Static files of the site; ``POST /results`` saved by :func:`save_results`."""

    study_dir: Path = Path(".")
    study_id: str = ""
    quiet: bool = False

    def end_headers(self):
        self.send_header("Cache-Control", "no-store")
        super().end_headers()

    def _reply(self, status: int, obj: dict) -> None:
        body = json.dumps(obj).encode()
        self.send_response(status)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def do_POST(self):  # noqa: N802 (http.server's name)
        if self.path.split("?")[0].rstrip("/") != "/results":
            return self._reply(404, {"error": "POST results to /results"})
        length = int(self.headers.get("Content-Length") or 0)
        if not 0 < length <= MAX_RESULTS_BYTES:
            return self._reply(413, {"error": f"a results CSV of 1 to {MAX_RESULTS_BYTES} bytes is expected"})
        try:
            saved = save_results(self.study_dir, self.rfile.read(length).decode("utf-8-sig"), self.study_id)
        except (SkinrenderError, UnicodeDecodeError) as exc:
            return self._reply(400, {"error": " ".join(str(exc).split())})
        if not self.quiet:
            print(f"saved {saved.relative_to(self.study_dir).as_posix()}", flush=True)
        return self._reply(200, {"saved": saved.name})

    def log_message(self, format, *args):  # noqa: A002 (http.server's signature)
        if not self.quiet:
            super().log_message(format, *args)


class StudyServer(ThreadingHTTPServer):
    """The study's server; ``url`` is where participants go."""

    daemon_threads = True

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        return f"http://{host}:{port}/"


def make_server(study_dir, *, host: str = "127.0.0.1", port: int = 8000, quiet: bool = False) -> StudyServer:
    """A server of the study folder ``study_dir`` (not started: call ``serve_forever``)."""
    site, public = study_site(study_dir)
    if not 0 <= int(port) <= 65535:
        raise SkinrenderError(f"--port must be in 0-65535 (got {port})")
    handler = type("StudyHandler", (_Handler,), {"study_dir": Path(study_dir), "study_id": public["study_id"],
                                                 "quiet": quiet})
    try:
        return StudyServer((host, int(port)), functools.partial(handler, directory=str(site)))
    except (OSError, ValueError) as exc:        # ValueError: a name the IDNA codec refuses, a NUL character
        raise SkinrenderError(_bind_error(host, int(port), exc)) from None


def _bind_error(host: str, port: int, exc: Exception) -> str:
    """Why ``host:port`` cannot be served, naming the option at fault."""
    why = getattr(exc, "strerror", None) or " ".join(str(exc).split()) or type(exc).__name__
    if isinstance(exc, (socket.gaierror, ValueError)) or getattr(exc, "errno", None) == errno.EADDRNOTAVAIL:
        return (f"--host {host!r} is not an IPv4 address or name of this machine ({why}); give one of its "
                "addresses: 127.0.0.1 (this machine only, the default) or 0.0.0.0 (every network it is on)")
    if exc.errno == errno.EADDRINUSE:
        return f"port {port} on {host} is already in use ({why}); choose another --port (0 picks a free one)"
    if exc.errno == errno.EACCES:
        return f"port {port} needs administrator rights ({why}); choose a --port of 1024 or more (0 picks a free one)"
    return f"cannot serve on {host}:{port} ({why}); check --host and --port"
