"""skinrender.study at its trust boundary (issue 21): nothing from a participant runs as script or renders as markup,
and the study server stores only complete, valid results within its caps.

* the report shows open answers and participant ids literally (rendered with markdown-it-py, the CommonMark
  reference's Python port, with raw HTML on);
* every response carries a Content-Security-Policy without inline script, and the survey has none;
* POSTs cut short, with a bad, missing, negative or duplicate Content-Length, chunked, oversized, stalled, forged
  or beyond the storage caps are refused with a 4xx, and nothing is stored;
* Hypothesis: random results CSVs through the parser and the analysis, random HTTP requests at a server on
  127.0.0.1: a result or a clean error, never a traceback, a 5xx or a partial file;
* a crafted ``?pid=`` link in Debian's Chromium (Playwright) runs no script.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
import shutil
import socket
import threading
import time
import urllib.parse
from html import unescape
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from skinrender.errors import SkinrenderError
from skinrender.study.analyze import analyze_rows, load_study, md_literal, report_markdown
from skinrender.study.results import COLUMNS, check_participant, parse_results, results_csv
from skinrender.study.serve import CONTENT_SECURITY_POLICY, MAX_POST_BYTES, make_server
from skinrender.study.trials import ITEM_PROMPTS, POSITIONS
from tests.study.test_study import fake_study, rows_choosing, wait_js, write_fake_study

CHROMIUM = shutil.which("chromium")
EVIL_PID = '"><img src=x onerror="window.__pwned=1"><script>window.__pwned=2</script>'
EVIL_ANSWER = ("![tracker](https://evil.example/t.png) <img src=https://evil.example/i.png onerror=alert(1)> "
               "<script>alert(2)</script> [click](javascript:alert(3)) <https://evil.example> `tick` ``two``")


# --------------------------------------------------------------------------- helpers

def answers(study: dict, pid: str, list_index: int = 0, fail_attention: bool = False) -> list[dict]:
    """A participant's complete answers (plus the open row), the attention checks failed when asked."""
    rows = rows_choosing(study, pid, list_index, lambda t, item: "proposed")
    if fail_attention:
        rows = [dict(r, response=next(p for p in POSITIONS if p != r["expected"])) if r["block"] == "attention"
                else r for r in rows]
        rows = [dict(r, chosen=r[r["response"]]) for r in rows]
    return rows


def with_open(rows: list[dict], text: str) -> list[dict]:
    last = rows[-1]
    return rows + [dict(last, trial_index=last["trial_index"] + 1, trial_id="open", block="open", face="", left="",
                        middle="", right="", item="open", response=text, chosen="", expected="", rt_ms=5)]


class _Tags(HTMLParser):
    def __init__(self):
        super().__init__()
        self.tags = []

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))


def tags_of(html: str) -> list[tuple[str, dict]]:
    p = _Tags()
    p.feed(html)
    return p.tags


# --------------------------------------------------------------------------- the report

def test_report_shows_participant_text_literally():
    markdown_it = pytest.importorskip("markdown_it")
    study = fake_study(2)
    files = [with_open(answers(study, "a"), EVIL_ANSWER), with_open(answers(study, EVIL_PID, 1, True), "fine")]
    for f in files:
        for r in f:
            r["source"] = f"{r['participant_id'][:3]}.csv"
    md = report_markdown({**analyze_rows(files, study), "files": []})
    html = markdown_it.MarkdownIt("commonmark", {"html": True}).render(md)
    assert {t for t, _ in tags_of(html)} <= {"h1", "h2", "p", "ul", "li", "table", "thead", "tbody", "tr", "th",
                                             "td", "code", "img"}
    assert [a["src"] for t, a in tags_of(html) if t == "img"] == ["figure.png"]    # the report's own figure only
    assert "javascript:" not in "".join(str(a) for _, a in tags_of(html))
    assert "&lt;script&gt;alert(2)&lt;/script&gt;" in html and "&quot;&gt;&lt;img src=x" in html   # shown, as text
    # the code spans give the text back exactly (whitespace runs as one space)
    code = re.findall(r"<code>(.*?)</code>", html)
    assert " ".join(EVIL_ANSWER.split()) in [unescape(c) for c in code]
    assert EVIL_PID in [unescape(c) for c in code]


@pytest.mark.parametrize("text", ["`", "a``b", "``", "line\nbreak\u2028and\x00nul", " lead", "trail` "])
def test_md_literal_is_one_code_span(text):
    markdown_it = pytest.importorskip("markdown_it")
    html = markdown_it.MarkdownIt("commonmark", {"html": True}).render(md_literal(text))
    got = re.fullmatch(r"<p><code>(.*)</code></p>\n", html, re.S)
    flat = "".join(c if c.isprintable() else "\ufffd" for c in " ".join(text.split()))
    assert got and unescape(got.group(1)) == flat


# --------------------------------------------------------------------------- the server

@pytest.fixture
def study_dir(tmp_path):
    study = fake_study(2)
    study["public"]["prompts"] = ITEM_PROMPTS
    return write_fake_study(tmp_path / "study", study)


@contextlib.contextmanager
def serving(study_dir, **kw):
    server = make_server(study_dir, port=0, quiet=True, **kw)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        yield server
    finally:
        server.shutdown()
        server.server_close()


def exchange(server, data: bytes, *, end: bool = True, timeout: float = 10.0) -> tuple[int, dict, bytes]:
    """Send ``data`` raw (then close our side unless ``end`` is false); the status, headers and body answered."""
    with socket.create_connection(server.server_address[:2], timeout=timeout) as s:
        s.sendall(data)
        if end:
            s.shutdown(socket.SHUT_WR)
        out = b""
        with contextlib.suppress(ConnectionResetError):
            while chunk := s.recv(65536):
                out += chunk
    head, _, body = out.partition(b"\r\n\r\n")
    lines = head.decode("iso-8859-1").split("\r\n")
    m = re.fullmatch(r"HTTP/1\.[01] (\d{3}) .*", lines[0])
    assert m, f"not an HTTP response: {out[:200]!r}"
    headers = dict(line.split(": ", 1) for line in lines[1:] if ": " in line)
    return int(m.group(1)), headers, body


def post(body: bytes, length=None, extra: str = "") -> bytes:
    cl = "" if length is False else f"Content-Length: {len(body) if length is None else length}\r\n"
    return f"POST /results HTTP/1.1\r\nHost: x\r\n{cl}{extra}\r\n".encode() + body


def stored(study_dir) -> list[str]:
    folder = study_dir / "results"
    return sorted(p.name for p in folder.iterdir()) if folder.exists() else []


def test_every_response_forbids_inline_script(study_dir):
    policy = dict(d.strip().split(" ", 1) for d in CONTENT_SECURITY_POLICY.split(";"))
    assert policy["script-src"] == "'self'" and "unsafe" not in policy["default-src"] + policy["script-src"]
    assert policy["object-src"] == "'none'" and "http" not in CONTENT_SECURITY_POLICY
    site = Path(__file__).resolve().parents[2] / "skinrender" / "study" / "web"
    for name in ("index.html", "study.js", "study.css"):
        shutil.copyfile(site / name, study_dir / "site" / name)
    with serving(study_dir) as server:
        for req in (b"GET / HTTP/1.0\r\n\r\n", b"GET /study.js HTTP/1.0\r\n\r\n", b"GET /nope HTTP/1.0\r\n\r\n",
                    b"DELETE / HTTP/1.0\r\n\r\n", post(b"x")):
            status, headers, _ = exchange(server, req)
            assert headers["Content-Security-Policy"] == CONTENT_SECURITY_POLICY, req
            assert headers["X-Content-Type-Options"] == "nosniff"
        status, _, body = exchange(server, b"GET / HTTP/1.0\r\n\r\n")
    assert status == 200
    tags = tags_of(body.decode())
    scripts = [a for t, a in tags if t == "script"]
    assert scripts and all(a.get("src") for a in scripts)                      # no inline script
    assert not [(t, k) for t, a in tags for k in a if k.startswith("on")]      # no event-handler attributes
    assert "innerHTML" not in (site / "study.js").read_text()


@pytest.mark.parametrize("case, status, words", [
    ("short", 400, "ended after"),
    ("no-length", 411, "Content-Length header is required"),
    ("negative", 400, "is not one byte count"),
    ("not-a-number", 400, "is not one byte count"),
    ("two-lengths", 400, "is not one byte count"),
    ("chunked", 411, "no Transfer-Encoding"),
    ("too-big", 413, f"1 to {MAX_POST_BYTES} bytes"),
    ("zero", 413, "1 to"),
    ("not-utf8", 400, "not UTF-8"),
    ("forged-rows", 400, "differ from the study's trial list"),
    ("incomplete", 400, "lack 3 and repeat 0 answers"),
    ("repeated", 400, "repeat 1 answers"),
    ("two-people", 400, "2 participants"),
    ("other-study", 400, "belong to study"),
])
def test_bad_posts_are_refused_and_nothing_is_stored(case, status, words, study_dir, capsys):
    good = results_csv(answers(load_study(study_dir), "p1")).encode()
    rows = parse_results(good.decode(), "t")
    req = {
        "short": post(good[:-30], len(good)),
        "no-length": post(good, False),
        "negative": post(good, -5),
        "not-a-number": post(good, "12abc"),
        "two-lengths": post(good, extra=f"Content-Length: {len(good) + 1}\r\n"),
        "chunked": post(b"5\r\nhello\r\n0\r\n\r\n", False, "Transfer-Encoding: chunked\r\n"),
        "too-big": post(b"", MAX_POST_BYTES + 1),
        "zero": post(b"", 0),
        "not-utf8": post(good.replace(b"p1", b"p\xff")),
        "forged-rows": post(results_csv([dict(r, left=r["middle"], middle=r["left"]) for r in rows]).encode()),
        "incomplete": post(results_csv(rows[:-3]).encode()),
        "repeated": post(results_csv(rows + rows[-1:]).encode()),
        "two-people": post(results_csv(rows + [dict(r, participant_id="p2") for r in rows]).encode()),
        "other-study": post(good.replace(b"teststudy", b"otherstudy")),
    }[case]
    with serving(study_dir) as server:
        got, headers, body = exchange(server, req)
    assert got == status and words in json.loads(body)["error"], body
    assert stored(study_dir) == []
    assert capsys.readouterr().err == ""                                   # no traceback, not a word


def test_a_stalled_upload_times_out_and_stores_nothing(study_dir, capsys):
    good = results_csv(answers(load_study(study_dir), "p1")).encode()
    with serving(study_dir, timeout_s=0.5) as server:
        t0 = time.monotonic()
        status, _, body = exchange(server, post(good[:100], len(good)), end=False)
        assert time.monotonic() - t0 < 5
    assert status == 408 and "nothing was saved" in json.loads(body)["error"]
    assert stored(study_dir) == [] and capsys.readouterr().err == ""


def test_storage_is_capped_by_count_and_by_bytes(study_dir):
    study = load_study(study_dir)
    bodies = [results_csv(answers(study, f"p{k}")).encode() for k in range(4)]
    with serving(study_dir, max_results=2) as server:
        codes = [exchange(server, post(b))[0] for b in bodies[:3]]
        status, _, body = exchange(server, post(bodies[3]))
    assert codes == [200, 200, 413] and status == 413 and "is full" in json.loads(body)["error"]
    assert stored(study_dir) == ["p0.csv", "p1.csv"]
    with serving(study_dir, max_results=10, max_stored_bytes=3 * len(bodies[0])) as server:   # counts what is there
        codes = [exchange(server, post(b))[0] for b in bodies[2:4]]
    assert codes == [200, 413] and stored(study_dir) == ["p0.csv", "p1.csv", "p2.csv"]


def test_any_method_and_path_gets_a_4xx_not_a_5xx(study_dir, capsys):
    with serving(study_dir) as server:
        for req in (b"PUT /results HTTP/1.1\r\nContent-Length: 0\r\n\r\n", b"BREW /pot HTTP/1.0\r\n\r\n",
                    b"GET /%00 HTTP/1.0\r\n\r\n", b"GET /%ed%a0%80 HTTP/1.0\r\n\r\n", b"HEAD /\x00 HTTP/1.0\r\n\r\n",
                    b"GET /../private/answer_key.json HTTP/1.0\r\n\r\n"):
            status, _, _ = exchange(server, req)
            assert 400 <= status < 500, req
    assert capsys.readouterr().err == ""


# --------------------------------------------------------------------------- fuzz: the results CSV

FUZZ_STUDY = fake_study(2)
FUZZ_GOOD = with_open(answers(FUZZ_STUDY, "fz"), "ok")
FUZZ_TEXT = results_csv(FUZZ_GOOD)


def _parse_and_analyze(text: str) -> None:
    """What ``study analyze`` does with a file's text: a result, or a SkinrenderError (nothing else)."""
    try:
        rows = parse_results(text, "fuzz.csv")
    except SkinrenderError:
        return
    for r in rows:
        r["source"] = "fuzz.csv"
    try:
        check_participant(rows[0]["participant_id"], rows, FUZZ_STUDY["public"])
        analyze_rows([rows], FUZZ_STUDY)
    except SkinrenderError:
        pass


@given(st.text(max_size=2000))
def test_fuzz_any_text_as_results(text):
    _parse_and_analyze(text)
    _parse_and_analyze(",".join(COLUMNS) + "\r\n" + text)


_cells = st.one_of(st.text(max_size=30), st.sampled_from(["", "0", "-1", "99", "1e9", "left", "open", "attention",
                                                          "forced-choice", "natural", "aroused", "s0000", "f01",
                                                          "teststudy", "\x00", '"', "\r\n"]))


@given(edits=st.lists(st.tuples(st.integers(0, len(FUZZ_GOOD) - 1), st.sampled_from(COLUMNS), _cells),
                      min_size=1, max_size=6),
       drop=st.lists(st.integers(0, len(FUZZ_GOOD) - 1), max_size=3))
def test_fuzz_edited_results(edits, drop):
    rows = [dict(r) for r in FUZZ_GOOD]
    for i, col, value in edits:
        rows[i][col] = value
    rows = [r for i, r in enumerate(rows) if i not in set(drop)]
    _parse_and_analyze(results_csv(rows) if rows else "")


@settings(max_examples=max(3, settings.default.max_examples // 8))       # each example runs the whole command
@given(edits=st.lists(st.tuples(st.integers(0, len(FUZZ_GOOD) - 1), st.sampled_from(COLUMNS), _cells),
                      max_size=3),
       raw=st.one_of(st.none(), st.binary(max_size=200)))
def test_fuzz_analyze_command_gives_a_report_or_one_line(edits, raw, tmp_path_factory):
    from skinrender.cli.main import main

    d = tmp_path_factory.mktemp("fz")
    study_dir = write_fake_study(d / "study", FUZZ_STUDY)
    rows = [dict(r) for r in FUZZ_GOOD]
    for i, col, value in edits:
        rows[i][col] = value
    (d / "a.csv").write_bytes(raw if raw is not None else results_csv(rows).encode())
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = main(["study", "analyze", str(d / "a.csv"), "--study", str(study_dir), "-o", str(d / "rep")])
    msg = err.getvalue().strip()
    if rc == 0:
        names = sorted(p.name for p in (d / "rep").iterdir())
        assert names == [".skinrender-output.json", "figure.png", "report.json", "report.md"]   # + ownership mark
    else:
        assert rc == 2 and msg.startswith("skinrender: error: ") and "\n" not in msg, msg
        assert not (d / "rep").exists()
    assert sorted(p.name for p in d.iterdir()) == sorted(["study", "a.csv"] + (["rep"] if rc == 0 else []))


# --------------------------------------------------------------------------- fuzz: HTTP requests

#: Wall-clock budget of the HTTP fuzz (s): examples past it are skipped, so a slow machine cannot hang the suite.
HTTP_FUZZ_BUDGET_S = 30.0

_methods = st.one_of(st.sampled_from(["GET", "HEAD", "POST", "PUT", "DELETE", "OPTIONS", "PATCH", "CONNECT",
                                      "TRACE"]), st.text("ABCDEFGHIJKLMNOPQRSTUVWXYZ_-", min_size=1, max_size=12))
_paths = st.one_of(st.sampled_from(["/", "/results", "/results/", "/results?x=1", "/trials.json", "/index.html",
                                    "/../private/answer_key.json", "/%2e%2e/private/answer_key.json", "//etc/passwd",
                                    "/%00", "/%ed%a0%80", "/stimuli/", "*"]),
                   st.text(max_size=60).map(lambda t: "/" + urllib.parse.quote(t, safe="/?=&%")))
_header_names = st.sampled_from(["Content-Length", "Content-Type", "Transfer-Encoding", "Expect", "Host",
                                 "Connection", "Range", "If-Modified-Since", "X-Anything"])
_header_values = st.one_of(st.sampled_from(["0", "-1", "1", "99999999999", "abc", "chunked", "100-continue",
                                            "bytes=0-10", "text/csv", "close", ""]),
                           st.text(st.characters(min_codepoint=32, max_codepoint=126), max_size=30))


@st.composite
def requests_(draw):
    body = draw(st.sampled_from([b"", FUZZ_TEXT.encode(), FUZZ_TEXT.encode()[: len(FUZZ_TEXT) // 2]])
                | st.binary(max_size=300))
    headers = draw(st.lists(st.tuples(_header_names, _header_values), max_size=5))
    kind = draw(st.sampled_from(["upload", "upload", "get", "any"]))      # most requests are what the survey sends
    if draw(st.booleans()) or kind == "upload":
        headers.append(("Content-Length", str(len(body) + draw(st.sampled_from([0, 0, 0, 1, -1, 50])))))
    method = {"upload": "POST", "get": draw(st.sampled_from(["GET", "HEAD"]))}.get(kind) or draw(_methods)
    path = "/results" if kind == "upload" and draw(st.integers(0, 3)) else draw(_paths)
    head = f"{method} {path} HTTP/1.{draw(st.integers(0, 1))}\r\n"
    head += "".join(f"{k}: {v}\r\n" for k, v in headers)
    return head.encode() + b"\r\n" + body


@pytest.fixture(scope="module")
def fuzz_server(tmp_path_factory):
    study = dict(FUZZ_STUDY)
    study_dir = write_fake_study(tmp_path_factory.mktemp("srv") / "study", study)
    (study_dir / "site" / "index.html").write_text("<!DOCTYPE html><title>t</title>")
    with serving(study_dir, timeout_s=1.0, max_results=50) as server:
        yield server, study_dir


def test_fuzz_http_requests(fuzz_server):
    server, study_dir = fuzz_server
    end = time.monotonic() + HTTP_FUZZ_BUDGET_S
    answered = []

    @given(req=requests_())
    def one(req):
        if time.monotonic() > end:
            return
        status, _, _ = exchange(server, req)
        answered.append(status)
        assert 100 <= status < 500, req
        for p in (study_dir / "results").iterdir() if (study_dir / "results").exists() else []:
            assert not p.name.startswith("."), p          # no partial file left
            rows = parse_results(p.read_text(), p.name)   # every stored file is a complete participant's
            check = check_participant(rows[0]["participant_id"], rows, FUZZ_STUDY["public"])
            assert not check["missing"] and not check["repeated"]

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        one()
    assert answered and "Traceback" not in err.getvalue() and "warning" not in err.getvalue(), err.getvalue()


# --------------------------------------------------------------------------- the survey in a real browser

def _tiny_webm(path: Path, shade: int) -> None:
    """A one-second 32 px VP9 clip (12 frames), all the survey needs to play."""
    import av

    with av.open(str(path), "w") as c:
        s = c.add_stream("libvpx-vp9", rate=12)
        s.width = s.height = 32
        s.pix_fmt = "yuv420p"
        for i in range(12):
            frame = av.VideoFrame.from_ndarray(np.full((32, 32, 3), (shade + 10 * i) % 256, np.uint8), format="rgb24")
            for pkt in s.encode(frame):
                c.mux(pkt)
        for pkt in s.encode():
            c.mux(pkt)


NODE = shutil.which("node")


@pytest.mark.skipif(NODE is None, reason="Node.js is not installed")
def test_survey_escapes_what_it_puts_into_html(tmp_path):
    """study.js's helpers under Node (the quick tier's stand-in for the browser test below)."""
    import subprocess

    js = Path(__file__).resolve().parents[2] / "skinrender" / "study" / "web" / "study.js"
    probe = ("const vm = require('vm'); const fs = require('fs'); const ctx = {window: {addEventListener() {}}};"
             "vm.runInNewContext(fs.readFileSync(process.argv[1], 'utf8'), ctx);"
             "const x = JSON.parse(process.argv[2]);"
             "console.log(JSON.stringify([ctx.srEscape(x), ctx.srPromptHtml(x), ctx.srFileStem(x), "
             "ctx.srPromptHtml('Which person appears most <b>alive</b>?')]))")
    out = subprocess.run([NODE, "-e", probe, str(js), json.dumps("\U0001f600" + EVIL_PID)], capture_output=True,
                         text=True, timeout=30, check=True).stdout
    escaped, prompt, stem, kept = json.loads(out)
    assert "<" not in escaped and '"' not in escaped and unescape(escaped) == "\U0001f600" + EVIL_PID
    assert prompt == escaped                        # no <b> in it, so nothing is restored
    assert kept == "Which person appears most <b>alive</b>?"
    assert stem == re.sub(r"[^A-Za-z0-9_-]", "_", "\U0001f600" + EVIL_PID)[:64]   # the server's name for the id


@pytest.mark.slow
@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed (scripts/setup.sh installs it)")
def test_a_crafted_pid_link_runs_no_script_in_chromium(tmp_path):
    from playwright.sync_api import sync_playwright

    from skinrender.study.build import _copy_site

    study = fake_study(1)
    study["public"]["prompts"] = ITEM_PROMPTS
    study_dir = write_fake_study(tmp_path / "study", study)
    _copy_site(study_dir / "site")
    (study_dir / "site" / "stimuli").mkdir()
    for k, sid in enumerate(study["key"]["stimuli"]):
        _tiny_webm(study_dir / "site" / "stimuli" / f"{sid}.webm", 60 * k)
    with serving(study_dir) as server, sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--autoplay-policy=no-user-gesture-required"])
        try:
            page = browser.new_page()
            errors, dialogs = [], []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.on("dialog", lambda d: (dialogs.append(d.message), d.dismiss()))
            page.add_init_script("window.__violations = []; document.addEventListener('securitypolicyviolation', "
                                 "e => window.__violations.push(e.violatedDirective + ' ' + e.blockedURI));")
            page.goto(server.url + "?list=0&pid=" + urllib.parse.quote(EVIL_PID))
            page.get_by_role("button", name="I agree").click(timeout=30000)
            while not page.locator("#sr-done").count():
                if page.locator(".sr-items").count():
                    wait_js(page, "Array.from(document.querySelectorAll('.sr-videos video')).every(v => !v.paused)")
                    text = page.inner_text(".sr-items")
                    for name in page.eval_on_selector_all(".sr-items input[value=left]", "els => els.map(e => e.name)"):
                        pos = next((q for q in POSITIONS if f"the {q.upper()} video" in text), "left")
                        page.check(f"input[name='{name}'][value='{pos if name == 'attention' else 'left'}']")
                    page.click("#jspsych-survey-html-form-next")
                elif page.locator("textarea").count():
                    page.fill("textarea", EVIL_ANSWER)
                    page.click("#jspsych-survey-text-next")
                elif page.locator("button.jspsych-btn").count():
                    page.locator("button.jspsych-btn").first.click()
                page.wait_for_timeout(40)
            wait_js(page, "document.getElementById('upload-status').dataset.state")
            state = page.evaluate("({pwned: window.__pwned, imgs: document.querySelectorAll('img, script:not([src])')"
                                  ".length, download: document.getElementById('download').getAttribute('download'), "
                                  "saved: document.getElementById('upload-status').dataset.state, "
                                  "violations: window.__violations})")
        finally:
            browser.close()
    assert not errors and not dialogs
    assert state["pwned"] is None and state["imgs"] == 0 and state["violations"] == []
    assert state["download"] == re.sub(r"[^A-Za-z0-9_-]", "_", EVIL_PID)[:64] + ".csv"
    assert state["saved"] == "saved"                          # the answers of a crafted id are still kept
    (saved,) = (study_dir / "results").iterdir()
    rows = parse_results(saved.read_text(), saved.name)
    assert {r["participant_id"] for r in rows} == {EVIL_PID} and rows[-1]["response"] == EVIL_ANSWER
