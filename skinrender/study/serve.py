"""``skinrender study serve STUDY/``: the survey on a local web server, and the answers it receives saved.

Python's ``http.server`` (``ThreadingHTTPServer`` with ``SimpleHTTPRequestHandler``, the standard library's
documentation) serves ``STUDY/site/`` and nothing above it (``private/`` is never served).  The server binds to
127.0.0.1 unless ``--host`` says otherwise.

**What it promises** (the README's Promises; ``tests/study/test_trust.py`` holds each):

* **Only complete, valid results are stored.**  A ``POST /results`` is saved only when its body is exactly its
  ``Content-Length`` (1 to :data:`MAX_POST_BYTES` bytes, one header, plain digits: a body cut short by a dropped
  upload, a missing, malformed, negative or oversized length and a chunked upload are refused without reading
  on), decodes as UTF-8, parses as a results CSV (:func:`skinrender.study.results.parse_results`, the parser of
  ``study analyze``) of this study, and is one participant's answers to every trial of their list, each once,
  consistent with the trial list (:func:`skinrender.study.results.check_participant`, the check of ``study
  analyze``).  It is written atomically (:func:`skinrender.io.atomic.atomic_path`) to
  ``STUDY/results/<participant_id>.csv`` (the id reduced to ``A-Za-z0-9_-``, 64 characters; ``-2``, ``-3``, ...
  when that name is taken: nothing is ever overwritten).
* **Bounded storage.**  At most ``max_results`` files (``--max-results``, default :data:`DEFAULT_MAX_RESULTS`) and
  ``max_stored_bytes`` (``--max-storage-mb``, default :data:`DEFAULT_MAX_STORED_BYTES`) in ``results/``, counting
  what was there when the server started; a POST beyond either is refused (413) and nothing is stored.
* **Every request gets a 4xx or a 2xx, never a 5xx and never a traceback.**  A refused POST is answered with a
  4xx and a JSON ``{"error": "..."}`` naming what is wrong; a method other than GET, HEAD and POST gets 405; a
  connection silent for ``timeout_s`` (default :data:`REQUEST_TIMEOUT_S`) is closed; a client that goes away is
  forgotten without a word, and anything unforeseen is one ``skinrender: warning:`` line on stderr (an answer
  that cannot be written to disk is a 500 with that line: the one 5xx, a fault of the server's disk, not of the
  request).
* **No script from outside runs in the survey.**  Every response carries :data:`CONTENT_SECURITY_POLICY` (scripts
  only from the site's own files: no inline script, no event-handler attributes, no ``eval``), ``nosniff`` and
  ``no-store``; ``study.js`` puts nothing from the link or the study's files into the page as HTML.
"""

from __future__ import annotations

import errno
import functools
import json
import re
import socket
import sys
import threading
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

from skinrender.checks import positive_float, positive_int
from skinrender.errors import SkinrenderError
from skinrender.io.atomic import atomic_path
from skinrender.study.results import check_participant, parse_results

__all__ = ["CONTENT_SECURITY_POLICY", "MAX_POST_BYTES", "DEFAULT_MAX_RESULTS", "DEFAULT_MAX_STORED_BYTES",
           "REQUEST_TIMEOUT_S", "ResultsStore", "StudyServer", "make_server", "study_site"]

#: Largest results body a POST may carry (bytes): a full survey of 18 faces and three experiments is about 50 kB.
MAX_POST_BYTES = 1_000_000
#: Default caps of ``STUDY/results/``: files, and bytes in all (200 MB: 4,000 full surveys of 50 kB).
DEFAULT_MAX_RESULTS = 10_000
DEFAULT_MAX_STORED_BYTES = 200_000_000
#: Seconds a connection may stay silent (request line, headers or body) before the server closes it.
REQUEST_TIMEOUT_S = 30.0
#: The survey's Content-Security-Policy (W3C CSP Level 3): everything from the site itself; no inline script or
#: event handlers (``script-src`` without ``'unsafe-inline'``), no ``eval``, no plugins, no other origin for images,
#: media, fonts or requests (blob: is what jsPsych's preload plays the clips from, data: the fonts jspsych.css
#: embeds), no framing by other sites.  Inline styles stay allowed: jsPsych's plugins lay out with ``style``
#: attributes.
CONTENT_SECURITY_POLICY = ("default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; "
                           "img-src 'self' data: blob:; font-src 'self' data:; media-src 'self' blob:; "
                           "connect-src 'self'; object-src 'none'; base-uri 'none'; form-action 'self'; "
                           "frame-ancestors 'none'")

#: Characters a participant id keeps in a results file name (others become ``_``).
_SAFE = re.compile(r"[^A-Za-z0-9_-]")


class _Refused(Exception):
    """A request refused with ``status`` and a one-line message."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status


def _one_line(exc: BaseException, limit: int = 500) -> str:
    """The message on one line, at most ``limit`` characters (it may quote a POSTed id of any length)."""
    line = " ".join(str(exc).split()) or type(exc).__name__
    return line if len(line) <= limit else line[:limit - 3] + "..."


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


class ResultsStore:
    """The answers a server receives: checked, capped and written atomically into ``folder`` (module docstring)."""

    def __init__(self, folder, public: dict, *, max_results: int = DEFAULT_MAX_RESULTS,
                 max_stored_bytes: int = DEFAULT_MAX_STORED_BYTES):
        self.folder, self.public = Path(folder), public
        self.max_results, self.max_stored_bytes = int(max_results), int(max_stored_bytes)
        if self.folder.exists() and not self.folder.is_dir():
            raise SkinrenderError(f"'{self.folder}' is not a folder: study serve saves the answers there; move it")
        stored = [p for p in self.folder.glob("*.csv") if not p.name.startswith(".")] if self.folder.is_dir() else []
        self.n_results, self.n_bytes = len(stored), sum(p.stat().st_size for p in stored)
        self._lock = threading.Lock()

    def check(self, body: bytes) -> tuple[str, str]:
        """The text and participant id of ``body``; a one-line error unless it is one participant's complete,
        consistent answers to this study (module docstring)."""
        try:
            text = body.decode("utf-8-sig")
        except UnicodeDecodeError:
            raise SkinrenderError("the POSTed results are not UTF-8 text") from None
        rows = parse_results(text, "POSTed")
        study_id = self.public["study_id"]
        ids = {r["study_id"] for r in rows}
        if ids != {study_id}:
            raise SkinrenderError(f"the POSTed results belong to study {', '.join(sorted(ids))}, not {study_id}")
        pids = {r["participant_id"] for r in rows}
        if len(pids) != 1:
            raise SkinrenderError(f"the POSTed results hold {len(pids)} participants' answers; POST one "
                                  "participant's results at a time")
        pid = pids.pop()
        p = check_participant(pid, [dict(r, source="POSTed") for r in rows], self.public)
        if p["missing"] or p["repeated"]:
            raise SkinrenderError(f"the POSTed results of participant {pid} lack {len(p['missing'])} and repeat "
                                  f"{p['repeated']} answers of list {p['list_index']}; the survey POSTs every "
                                  "answer once")
        return text, pid

    def save(self, body: bytes) -> Path:
        """:meth:`check` ``body``, then write it under a new name within the caps; returns the path."""
        text, pid = self.check(body)
        name = _SAFE.sub("_", pid)[:64] or "participant"
        with self._lock:                      # two uploads never pick the same name nor pass the caps together
            if self.n_results >= self.max_results or self.n_bytes + len(body) > self.max_stored_bytes:
                raise _Refused(413, f"the study's results folder is full ({self.n_results} files, {self.n_bytes} "
                               f"bytes; the server stores at most {self.max_results} files and "
                               f"{self.max_stored_bytes} bytes): nothing was saved; please download your answers "
                               "and send them to the researchers")
            self.folder.mkdir(exist_ok=True)
            n, target = 1, self.folder / f"{name}.csv"
            while target.exists():
                n += 1
                target = self.folder / f"{name}-{n}.csv"
            with atomic_path(target) as tmp:
                tmp.write_text(text, encoding="utf-8", newline="")
            self.n_results += 1
            self.n_bytes += target.stat().st_size
        return target


class _Handler(SimpleHTTPRequestHandler):
    """Static files of the site; ``POST /results`` saved by the server's :class:`ResultsStore`."""

    quiet: bool = False
    timeout = REQUEST_TIMEOUT_S               # socketserver.StreamRequestHandler: the connection's socket timeout

    def end_headers(self):
        self.send_header("Cache-Control", "no-store")
        self.send_header("Content-Security-Policy", CONTENT_SECURITY_POLICY)
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Referrer-Policy", "no-referrer")
        super().end_headers()

    def send_error(self, code, message=None, explain=None):
        if code == 505:                       # a client's HTTP version: its fault, not the server's
            code, message = 400, "HTTP/1.0 or HTTP/1.1 expected"
        super().send_error(code, message, explain)

    def send_head(self):
        try:
            return super().send_head()
        except ValueError:                    # a NUL or a lone surrogate in the path (open() refuses it): no such file
            self.send_error(404, "File not found")
            return None

    def __getattr__(self, name):
        if name.startswith("do_"):            # any other method: 405, not http.server's 501
            return self._method_not_allowed
        raise AttributeError(name)

    def _method_not_allowed(self):
        self.close_connection = True
        self.send_response(405)
        self.send_header("Allow", "GET, HEAD, POST")
        self.send_header("Content-Length", "0")
        self.end_headers()

    def _reply(self, status: int, obj: dict) -> None:
        body = json.dumps(obj).encode()
        self.send_response(status)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def _body(self) -> bytes:
        """The request's body, exactly its Content-Length; :class:`_Refused` for anything else."""
        if self.headers.get_all("Transfer-Encoding"):
            raise _Refused(411, "send the results with a Content-Length (no Transfer-Encoding)")
        lengths = {v.strip() for v in self.headers.get_all("Content-Length") or []}
        if not lengths:
            raise _Refused(411, "a Content-Length header is required")
        text = lengths.pop()
        if lengths or not re.fullmatch(r"[0-9]{1,9}", text):
            raise _Refused(400, f"Content-Length {text[:40]!r} is not one byte count")
        length = int(text)
        if not 0 < length <= MAX_POST_BYTES:
            raise _Refused(413, f"a results CSV of 1 to {MAX_POST_BYTES} bytes is expected (Content-Length {length})")
        try:
            body = self.rfile.read(length)
        except (TimeoutError, ConnectionError) as exc:
            raise _Refused(408, f"the upload stopped ({_one_line(exc)}); nothing was saved") from None
        if len(body) != length:
            raise _Refused(400, f"the upload ended after {len(body)} of its {length} bytes; nothing was saved")
        return body

    def do_POST(self):  # noqa: N802 (http.server's name)
        self.close_connection = True          # a refused body is never read as the next request
        if self.path.split("?")[0].rstrip("/") != "/results":
            return self._reply(404, {"error": "POST results to /results"})
        try:
            saved = self.server.store.save(self._body())
        except _Refused as exc:
            return self._reply(exc.status, {"error": _one_line(exc)})
        except SkinrenderError as exc:
            return self._reply(400, {"error": _one_line(exc)})
        except OSError as exc:                # the server's disk, not the request
            print(f"skinrender: warning: could not save an answer ({_one_line(exc)}); check the free disk space "
                  f"of {self.server.store.folder}", file=sys.stderr, flush=True)
            return self._reply(500, {"error": "the server could not save the results; please download your "
                                              "answers and send them to the researchers"})
        if not self.quiet:
            print(f"saved results/{saved.name}", flush=True)
        return self._reply(200, {"saved": saved.name})

    def log_message(self, format, *args):  # noqa: A002 (http.server's signature)
        if not self.quiet:
            super().log_message(format, *args)


class StudyServer(ThreadingHTTPServer):
    """The study's server; ``url`` is where participants go, ``store`` keeps what they POST."""

    daemon_threads = True
    store: ResultsStore

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        return f"http://{host}:{port}/"

    def handle_error(self, request, client_address):
        """A client that went away is forgotten; anything else is one warning line, not socketserver's traceback."""
        exc = sys.exc_info()[1]
        if isinstance(exc, (ConnectionError, TimeoutError)):
            return
        print(f"skinrender: warning: a request from {client_address[0]} failed ({type(exc).__name__}: "
              f"{_one_line(exc, 200)}); the server goes on", file=sys.stderr, flush=True)


def make_server(study_dir, *, host: str = "127.0.0.1", port: int = 8000, quiet: bool = False,
                max_results: int = DEFAULT_MAX_RESULTS, max_stored_bytes: int = DEFAULT_MAX_STORED_BYTES,
                timeout_s: float = REQUEST_TIMEOUT_S) -> StudyServer:
    """A server of the study folder ``study_dir`` (not started: call ``serve_forever``)."""
    site, public = study_site(study_dir)
    if not 0 <= int(port) <= 65535:
        raise SkinrenderError(f"--port must be in 0-65535 (got {port})")
    positive_int("--max-results", max_results)
    positive_int("max_stored_bytes", max_stored_bytes)
    store = ResultsStore(Path(study_dir) / "results", public, max_results=max_results,
                         max_stored_bytes=max_stored_bytes)
    handler = type("StudyHandler", (_Handler,), {"quiet": quiet, "timeout": positive_float("timeout_s", timeout_s)})
    try:
        server = StudyServer((host, int(port)), functools.partial(handler, directory=str(site)))
    except (OSError, ValueError) as exc:        # ValueError: a name the IDNA codec refuses, a NUL character
        raise SkinrenderError(_bind_error(host, int(port), exc)) from None
    server.store = store
    return server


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
