"""skinrender.study: the perception-study kit.

* a study built from a tiny photo, completed in Debian's headless Chromium (Playwright) by two scripted
  participants, its answers checked in the CSV and analysed (``slow``: the build runs the learned mask);
* the analysis against hand-computed counts, proportions, chi2 and majority votes, and the false-positive rate of a
  null simulation; the simulated power against the noncentral chi-square;
* bad input: one-line errors.

``SKINRENDER_STUDY_DOCS=docs python -m pytest tests/study/test_study.py`` also writes the README's pictures there.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import statistics
import threading
import urllib.error
import urllib.request
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from skinrender.cli.main import main
from skinrender.errors import SkinrenderError
from skinrender.study.analyze import analyze_rows, load_study
from skinrender.study.results import COLUMNS, parse_results, results_csv
from skinrender.study.simulate import (choice_probabilities, cohens_w, participants_needed, rejection_rate,
                                       simulate_participants)
from skinrender.study.trials import (EXPERIMENT_CONDITIONS, POSITIONS, arousal_condition, items_of, target_pair,
                                     trial_lists)

CHROMIUM = shutil.which("chromium")
DOCS = os.environ.get("SKINRENDER_STUDY_DOCS")


# --------------------------------------------------------------------------- helpers

def fake_study(n_faces: int, experiments=("forced-choice",), n_lists: int = 6, seed: int = 0) -> dict:
    """A study's trial lists and answer key as ``study build`` writes them, without clips (stimulus ids s0000...)."""
    faces = [f"f{i + 1:02d}" for i in range(n_faces)]
    design, stimuli, key = [], {}, {}
    for e in experiments:
        conds = EXPERIMENT_CONDITIONS.get(e) or tuple(arousal_condition(b) for b in (60, 90, 120))
        t, c = target_pair(e, conds)
        design.append({"experiment": e, "conditions": list(conds), "items": list(items_of(e)), "target": t,
                       "comparison": c})
        for f in faces:
            for cond in conds:
                sid = f"s{len(key):04d}"
                stimuli[(e, f, cond)] = sid
                key[sid] = {"face": f, "experiment": e, "condition": cond}
    lists = trial_lists(stimuli, faces, [(d["experiment"], tuple(d["conditions"])) for d in design],
                        n_lists=n_lists, seed=seed)
    return {"public": {"study_id": "teststudy", "lists": lists, "completion_code": "X"},
            "key": {"study_id": "teststudy", "design": design, "faces": {f: {} for f in faces}, "stimuli": key}}


def write_fake_study(folder: Path, study: dict) -> Path:
    (folder / "site").mkdir(parents=True)
    (folder / "private").mkdir()
    (folder / "site" / "trials.json").write_text(json.dumps(study["public"]))
    (folder / "private" / "answer_key.json").write_text(json.dumps(study["key"]))
    return folder


def rows_choosing(study: dict, pid: str, list_index: int, choose) -> list[dict]:
    """Rows of a participant who picks, in each trial and item, the position holding ``choose(trial, item)``'s
    condition (attention checks answered as asked)."""
    key = study["key"]["stimuli"]
    rows = []
    for i, t in enumerate(study["public"]["lists"][list_index]["trials"]):
        for item in t["items"]:
            if t["block"] == "attention":
                pos = t["expected"]
            else:
                want = choose(t, item)
                pos = next(p for p in POSITIONS if key[t["positions"][p]]["condition"] == want)
            rows.append({"study_id": "teststudy", "participant_id": pid, "list_index": list_index, "trial_index": i,
                         "trial_id": t["trial_id"], "block": t["block"], "face": t["face"], **t["positions"],
                         "item": item, "response": pos, "chosen": t["positions"][pos],
                         "expected": t.get("expected", ""), "rt_ms": 1000, "source": f"{pid}.csv"})
    return rows


def run_cli(argv, capsys) -> tuple[int, str]:
    rc = main(argv)
    return rc, capsys.readouterr().err.strip()


# --------------------------------------------------------------------------- trial lists

def test_positions_are_counterbalanced_and_orders_seeded():
    study = fake_study(6, experiments=("forced-choice", "arousal"))
    key = study["key"]["stimuli"]
    lists = study["public"]["lists"]
    orders = {}              # (face, experiment) -> orders over the 6 lists
    for lst in lists:
        per_list = Counter()
        for t in lst["trials"]:
            if t["block"] == "attention":
                assert t["expected"] in POSITIONS and t["items"] == ["attention"]
                continue
            order = tuple(key[t["positions"][p]]["condition"] for p in POSITIONS)
            orders.setdefault((t["face"], t["block"]), []).append(order)
            per_list.update((t["block"], p, c) for p, c in zip(POSITIONS, order))
        assert set(per_list.values()) == {2}       # 6 faces: each condition twice at each position in one list
        assert sum(t["block"] == "attention" for t in lst["trials"]) == 2      # one check per block
    assert all(len(set(o)) == 6 for o in orders.values())     # every face in all 3! orders over 6 lists
    face_orders = [[t["face"] for t in lst["trials"] if t["block"] == "forced-choice"] for lst in lists]
    assert len({tuple(f) for f in face_orders}) > 1                       # face order differs between lists
    again = fake_study(6, experiments=("forced-choice", "arousal"))["public"]["lists"]
    assert again == lists                                                  # seeded
    assert fake_study(6, experiments=("forced-choice", "arousal"), seed=1)["public"]["lists"] != lists


# --------------------------------------------------------------------------- analysis against hand computation

def _binom_two_sided_half(k: int, n: int) -> float:
    """Exact two-sided binomial p at 1/2, by hand: twice the smaller tail, at most 1."""
    tail = sum(math.comb(n, i) for i in range(min(k, n - k) + 1)) / 2 ** n
    return min(1.0, 2 * tail)


def test_analysis_matches_hand_computation():
    study = fake_study(2, n_lists=6)
    # what each of three participants picks, per face and item (conditions of forced-choice)
    picks = {
        "a": {"f01": ["proposed", "proposed", "baseline", "proposed", "original"],
              "f02": ["proposed", "original", "proposed", "proposed", "proposed"]},
        "b": {"f01": ["proposed", "baseline", "proposed", "original", "proposed"],
              "f02": ["original", "original", "proposed", "baseline", "proposed"]},
        "c": {"f01": ["baseline", "proposed", "original", "proposed", "proposed"],
              "f02": ["proposed", "baseline", "original", "proposed", "baseline"]},
    }
    items = list(items_of("forced-choice"))
    files = [rows_choosing(study, pid, li, lambda t, item, p=p: p[t["face"]][items.index(item)])
             for li, (pid, p) in enumerate(picks.items())]
    rep = analyze_rows(files, study)
    e = rep["experiments"][0]
    conds = ["original", "baseline", "proposed"]
    flat = [c for p in picks.values() for f in p.values() for c in f]
    obs = [flat.count(c) for c in conds]
    assert obs == [7, 6, 17] and e["overall"]["counts"] == obs
    n = sum(obs)
    chi2 = sum((o - n / 3) ** 2 / (n / 3) for o in obs)
    assert e["overall"]["chi2"]["df"] == 2 and e["overall"]["chi2"]["n"] == 30
    assert e["overall"]["chi2"]["statistic"] == pytest.approx(chi2, rel=1e-12)
    assert e["overall"]["chi2"]["p"] == pytest.approx(math.exp(-chi2 / 2), rel=1e-9)   # chi2 sf, 2 df
    assert e["overall"]["proportions"] == pytest.approx([o / n for o in obs], abs=1e-12)
    # SE across faces: the two faces' proportions of each condition
    per_face = {f: [sum(p[f].count(c) for p in picks.values()) / 15 for c in conds] for f in ("f01", "f02")}
    se = [statistics.stdev([per_face["f01"][k], per_face["f02"][k]]) / math.sqrt(2) for k in range(3)]
    assert e["overall"]["se_across_faces"] == pytest.approx(se, abs=1e-12)
    # per item: "natural" got proposed 4, original 1, baseline 1
    nat = e["per_item"]["natural"]
    assert nat["counts"] == [1, 1, 4]
    assert nat["chi2"]["statistic"] == pytest.approx(((1 - 2) ** 2 * 2 + (4 - 2) ** 2) / 2)
    # pairwise proposed vs baseline: 17 against 6
    assert e["overall"]["pairwise"]["p"] == pytest.approx(_binom_two_sided_half(17, 6 + 17), rel=1e-9)
    # majority per face and item, by hand: winners of the ten cells (ties apart)
    wins, ties = Counter(), 0
    for f in ("f01", "f02"):
        for k in range(5):
            c = Counter(p[f][k] for p in picks.values()).most_common()
            if len(c) > 1 and c[0][1] == c[1][1]:
                ties += 1
            else:
                wins[c[0][0]] += 1
    assert e["majority"]["wins"] == [wins[c] for c in conds] and e["majority"]["ties"] == ties
    assert (wins["proposed"], wins["original"], wins["baseline"], ties) == (8, 1, 0, 1)   # f01/animated: a tie


def test_checks_report_duplicates_missing_and_attention():
    study = fake_study(2)
    a = rows_choosing(study, "a", 0, lambda t, item: "proposed")
    b = rows_choosing(study, "b", 1, lambda t, item: "original")
    b = [dict(r, response="left" if r["expected"] != "left" else "right") if r["block"] == "attention" else r
         for r in b]
    b = [dict(r, chosen=r[r["response"]]) for r in b]
    dup = [dict(r, source="copy.csv") for r in a]
    short = rows_choosing(study, "c", 2, lambda t, item: "baseline")[:-7]
    rep = analyze_rows([a, b, dup, short], study)
    ch = rep["checks"]
    assert ch["duplicates"] == [{"participant_id": "a", "kept": "a.csv", "dropped": "copy.csv"}]
    assert ch["excluded"] == ["b"] and ch["attention_failed"] == {"b": 1}
    assert len(ch["missing"]["c"]) == 7 and ch["participants"] == 3 and ch["included"] == 2
    assert rep["experiments"][0]["n_participants"] == 2
    lenient = analyze_rows([a, b], study, max_attention_failures=1)["checks"]
    assert lenient["excluded"] == [] and lenient["included"] == 2


def test_simulated_study_recovers_its_effect(tmp_path):
    """40 simulated participants, 18 faces (the paper's design): the target's share within a binomial band."""
    from scipy.stats import binom

    study = fake_study(18, experiments=("forced-choice", "ablation", "arousal"))
    files = simulate_participants(study, 40, p_target=0.386, seed=3)
    for f in files:
        for r in f:
            r["source"] = f"{r['participant_id']}.csv"
    rep = analyze_rows(files, study)
    for e in rep["experiments"]:
        n = e["overall"]["chi2"]["n"]
        assert n == 40 * 18 * len(e["items"])
        lo, hi = binom.interval(0.999, n, 0.386)
        k = e["overall"]["counts"][e["conditions"].index(e["target"])]
        assert lo <= k <= hi
    assert rep["experiments"][0]["overall"]["chi2"]["p"] < 0.05      # 3600 selections, w = 0.11: power ~1
    if DOCS:
        from skinrender.study.figures import selection_figure

        Path(DOCS).mkdir(exist_ok=True)
        selection_figure(rep["experiments"], Path(DOCS) / "study_analysis.png")


def test_null_simulation_gives_alpha_false_positives():
    """Under no effect, p < 0.05 in about 5 % of simulated studies: within the 99.9 % binomial band."""
    from scipy.stats import binom

    runs = 4000
    rate = rejection_rate(40, 18, 5, [1 / 3] * 3, alpha=0.05, n_sims=runs, seed=11)
    lo, hi = binom.interval(0.999, runs, 0.05)
    assert lo / runs <= rate <= hi / runs
    # the whole pipeline (simulated CSV rows -> checks -> counts -> chi2), fewer runs
    study = fake_study(3)
    pvals = []
    for seed in range(300):
        files = simulate_participants(study, 6, p_target=1 / 3, seed=seed)
        for f in files:
            for r in f:
                r["source"] = r["participant_id"]
        pvals.append(analyze_rows(files, study)["experiments"][0]["overall"]["chi2"]["p"])
    lo, hi = binom.interval(0.999, 300, 0.05)
    assert lo <= sum(p < 0.05 for p in pvals) <= hi


def test_power_agrees_with_the_noncentral_chi_square():
    """Participants needed by simulation vs the noncentral chi-square's power (lambda = N w^2, Cohen 1988)."""
    from scipy.stats import chi2, ncx2

    probs = list(choice_probabilities(["t", "o1", "o2"], "t", 0.386).values())
    w = cohens_w(probs)
    crit = chi2.ppf(0.95, 2)
    analytic = next(n for n in range(1, 1000) if ncx2.sf(crit, 2, n * 18 * 5 * w ** 2) >= 0.8)
    r = participants_needed(18, 5, probs, power=0.8, alpha=0.05, n_sims=4000, seed=0)
    assert abs(r["participants"] - analytic) <= 1 and r["power"] >= 0.8
    assert w == pytest.approx(math.sqrt(3 * ((0.386 - 1 / 3) ** 2 + 2 * ((1 - 0.386) / 2 - 1 / 3) ** 2)))


# --------------------------------------------------------------------------- bad input: one line, exit 2

@pytest.fixture
def study_dir(tmp_path):
    return write_fake_study(tmp_path / "study", fake_study(2))


def _csv(tmp_path, name, rows) -> Path:
    p = tmp_path / name
    p.write_text(results_csv(rows))
    return p


@pytest.mark.parametrize("case, words", [
    ("missing", "does not exist"),
    ("columns", "lacks the columns"),
    ("binary", "not a text"),
    ("empty", "lacks the columns"),
    ("response", "is not one of left, middle, right"),
    ("other-study", "belongs to study"),
    ("positions", "differ from the study's trial list"),
    ("list", "is not one list"),
])
def test_bad_results_are_one_line_errors(case, words, study_dir, tmp_path, capsys):
    study = load_study(study_dir)
    rows = rows_choosing(study, "a", 0, lambda t, item: "proposed")
    path = tmp_path / "a.csv"
    if case == "columns":
        path.write_text("participant_id,response\np,left\n")
    elif case == "binary":
        path.write_bytes(b"\xff\xfe\x00\x81" * 10)
    elif case == "empty":
        path.write_text("")
    elif case == "response":
        path = _csv(tmp_path, "a.csv", [dict(rows[0], response="top")])
    elif case == "other-study":
        path = _csv(tmp_path, "a.csv", [dict(r, study_id="elsewhere") for r in rows])
    elif case == "positions":
        path = _csv(tmp_path, "a.csv", [dict(rows[0], left=rows[0]["middle"], middle=rows[0]["left"])] + rows[1:])
    elif case == "list":
        path = _csv(tmp_path, "a.csv", [dict(r, list_index=99) for r in rows])
    rc, err = run_cli(["study", "analyze", str(path), "--study", str(study_dir), "-o", str(tmp_path / "rep")], capsys)
    assert rc == 2 and err.startswith("skinrender: error: ") and words in err and "\n" not in err
    assert not (tmp_path / "rep").exists()


@pytest.mark.parametrize("argv, words", [
    (["study", "build", "nope.png", "-o", "{t}/s"], "does not exist"),
    (["study", "build", "{t}/x.txt", "-o", "{t}/s"], "unknown type"),
    (["study", "build", "{t}/x.png", "-o", "{t}/s", "--experiments", "forced-choice,colour"], "--experiments"),
    (["study", "build", "{t}/x.png", "-o", "{t}/s", "--arousal-bpm", "60,90"], "three heart rates"),
    (["study", "build", "{t}/x.png", "-o", "{t}/s", "--fps", "5"], "Nyquist"),
    (["study", "build", "{t}/x.png", "{t}/x.png", "-o", "{t}/s"], "given twice"),
    (["study", "build", "{t}/x.png", "-o", "{t}/s", "--lists", "0"], "--lists"),
    (["study", "serve", "{t}"], "not a study folder"),
    (["study", "analyze", "{t}/x.png", "--study", "{t}", "-o", "{t}/r"], "not a study folder"),
    (["study", "simulate", "{t}", "-o", "{t}/r"], "not a study folder"),
    (["study", "power", "--p-target", "1.5"], "--p-target"),
    (["study", "power", "--faces", "0"], "--faces"),
    (["study", "power", "--p-target", "0.3333333333"], "more than"),
])
def test_bad_commands_are_one_line_errors(argv, words, tmp_path, capsys):
    (tmp_path / "x.png").write_bytes(b"")            # refused before it is read, or read as a broken image
    (tmp_path / "x.txt").write_text("x")
    rc, err = run_cli([a.replace("{t}", str(tmp_path)) for a in argv], capsys)
    assert rc == 2 and err.startswith("skinrender: error: ") and words in err and "\n" not in err
    assert not (tmp_path / "s").exists() and not (tmp_path / "r").exists()


def test_missing_answer_key_is_refused(study_dir, tmp_path, capsys):
    (study_dir / "private" / "answer_key.json").unlink()
    p = _csv(tmp_path, "a.csv", [dict.fromkeys(COLUMNS, "x") | {"list_index": 0, "trial_index": 0,
                                                               "response": "left"}])
    rc, err = run_cli(["study", "analyze", str(p), "--study", str(study_dir), "-o", str(tmp_path / "r")], capsys)
    assert rc == 2 and "answer_key.json' is missing" in err


def test_serve_saves_good_posts_atomically_and_refuses_bad_ones(study_dir):
    from skinrender.study.serve import make_server

    server = make_server(study_dir, port=0, quiet=True)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        study = load_study(study_dir)
        good = results_csv(rows_choosing(study, "p/1", 0, lambda t, item: "proposed")).encode()

        def post(body):
            req = urllib.request.Request(server.url + "results", data=body, method="POST")
            try:
                with urllib.request.urlopen(req, timeout=10) as r:
                    return r.status, json.loads(r.read())
            except urllib.error.HTTPError as exc:
                return exc.code, json.loads(exc.read())

        assert post(good) == (200, {"saved": "p_1.csv"})
        assert post(good) == (200, {"saved": "p_1-2.csv"})            # never overwritten
        status, msg = post(b"a,b\n1,2\n")
        assert status == 400 and "lacks the columns" in msg["error"]
        status, msg = post(good.replace(b"teststudy", b"otherstudy"))
        assert status == 400 and "belong to study otherstudy" in msg["error"]
        with urllib.request.urlopen(server.url + "trials.json", timeout=10) as r:
            assert json.loads(r.read())["study_id"] == "teststudy"
        with pytest.raises(urllib.error.HTTPError):                   # the private folder is never served
            urllib.request.urlopen(server.url + "../private/answer_key.json", timeout=10)
    finally:
        server.shutdown()
        server.server_close()
    saved = sorted(p.name for p in (study_dir / "results").iterdir())
    assert saved == ["p_1-2.csv", "p_1.csv"]
    assert (study_dir / "results" / "p_1.csv").read_bytes() == good


# --------------------------------------------------------------------------- the built study in a real browser

@pytest.fixture(scope="module")
def built_study(tmp_path_factory, fast_lut):
    """A study of one 128 px face (scikit-image's astronaut): forced-choice and arousal, 2 s clips at 12 fps."""
    import imageio.v3 as iio
    from skimage import data, transform

    from skinrender.study.build import StudyOptions, build_study

    import skinrender.optics.lut as lut

    d = tmp_path_factory.mktemp("study")
    face = (transform.resize(data.astronaut()[:256, 100:356], (128, 128), anti_aliasing=True) * 255).astype(np.uint8)
    iio.imwrite(d / "astronaut.png", face)
    opts = StudyOptions(experiments=("forced-choice", "arousal"), duration_s=2.0, fps=12.0, lists=6, seed=0)
    full_path = lut.default_lut_path
    # the amplitude's calibration reads the coarse test table (conftest's fast_lut, seconds to build) instead of
    # building the full one (75 s): what is checked here is the kit, not the amplitude's last digit
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(lut, "default_lut_path", lambda fast=False, **kw: full_path(True, **kw))
        build_study([d / "astronaut.png"], d / "study", opts, progress=False)
    return d / "study"


@pytest.mark.slow
def test_built_study_hides_the_key_and_states_the_loss(built_study):
    from skinrender.io.media import read_video_frames

    public = json.loads((built_study / "site" / "trials.json").read_text())
    key = json.loads((built_study / "private" / "answer_key.json").read_text())
    text = (built_study / "site" / "trials.json").read_text()
    for word in ("original", "baseline", "proposed", "bpm", "astronaut"):
        assert word not in text
    served = sorted(p.name for p in (built_study / "site" / "stimuli").iterdir())
    assert served == sorted(Path(v["file"]).name for v in key["stimuli"].values()) and len(served) == 6
    assert all(len(Path(n).stem) == 12 for n in served)
    for sid, v in key["stimuli"].items():
        side = json.loads((built_study / "private" / "stimuli" / f"{sid}.json").read_text())
        assert side["loss"]["decoded_bit_exact"] and side["bits_per_channel"] == 8
        # TPDF dither of +-1 LSB plus rounding: error variance 1/6 + 1/12, RMS 0.5 code values (Vanderkooy 1987)
        assert side["loss"]["rms_error_code_values"] == pytest.approx(0.5, abs=0.02)
    # the pulse survives: per-frame mean green of the web clip follows the 16-bit master's
    sid = next(s for s, v in key["stimuli"].items() if v["condition"] == "proposed-120bpm")
    master = np.array([f[..., 1].mean() for f in read_video_frames(built_study / key["stimuli"][sid]["master"])])
    web = np.array([f[..., 1].mean() for f in read_video_frames(built_study / "site" / "stimuli" / f"{sid}.webm")])
    assert master.std() > 0.005 and np.corrcoef(master, web)[0, 1] > 0.9
    assert public["lists"][0]["trials"] and len(public["lists"]) == 6


def _circular_spread(times, duration):
    """Largest distance between clip times on a loop of ``duration`` (a clip that just wrapped is near the others)."""
    t = np.sort(np.mod(times, duration))
    gaps = np.diff(np.concatenate([t, [t[0] + duration]]))
    return float(duration - gaps.max())


def wait_js(page, expression: str, timeout_ms: int = 20000) -> None:
    """Wait until ``expression`` is truthy in the page.  Playwright's ``wait_for_function`` polls through ``eval``,
    which the survey's Content-Security-Policy (skinrender.study.serve) forbids; ``evaluate`` is not subject to it."""
    for _ in range(timeout_ms // 50):
        if page.evaluate(expression):
            return
        page.wait_for_timeout(50)
    raise TimeoutError(f"waited {timeout_ms} ms for {expression}")


def _do_trial(page, rng, fail_attention, log, shot):
    """Answer one trial: wait for the three clips to play, measure their sync, choose, submit."""
    wait_js(page, "Array.from(document.querySelectorAll('.sr-videos video'))"
                  ".every(v => !v.paused && v.currentTime > 0.1)")
    spreads = []
    for _ in range(6):
        st = page.evaluate("Array.from(document.querySelectorAll('.sr-videos video'), "
                           "v => [v.currentTime, v.duration, v.paused])")
        spreads.append(_circular_spread([s[0] for s in st], st[0][1]))
        assert not any(s[2] for s in st)
        page.wait_for_timeout(150)
    shown = page.evaluate("Object.fromEntries(Array.from(document.querySelectorAll('.sr-videos video'), "
                          "v => [v.dataset.position, v.dataset.stimulus]))")
    if shot is not None:
        page.screenshot(path=str(shot), full_page=True)
    trial_id = page.get_attribute(".sr-videos", "data-trial-id")
    names = page.eval_on_selector_all(".sr-items input[value=left]", "els => els.map(e => e.name)")
    for name in names:
        if name == "attention":
            text = page.inner_text(".sr-items")
            asked = next(p for p in POSITIONS if f"the {p.upper()} video" in text)
            pos = next(p for p in POSITIONS if p != asked) if fail_attention else asked
        else:
            pos = POSITIONS[int(rng.integers(3))]
        page.check(f"input[name='{name}'][value='{pos}']")
        log.append({"trial_id": trial_id, "item": name, "response": pos, "shown": shown})
    page.click("#jspsych-survey-html-form-next")
    return max(spreads)


def _participant(browser, url, rng, fail_attention, tmp, shot=None):
    """One scripted participant from consent to the completion code; returns its log, CSV and sync spreads."""
    page = browser.new_page(viewport={"width": 1100, "height": 760})
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(url)
    page.get_by_role("button", name="I agree").click(timeout=60000)
    page.get_by_role("button", name="Start").click()
    log, spreads, failed = [], [], False
    while not page.locator("#sr-done").count():
        if page.locator(".sr-videos video").count():
            first_attention = fail_attention and not failed and page.locator("input[name=attention]").count()
            spreads.append(_do_trial(page, rng, first_attention, log, shot if not spreads else None))
            failed = failed or bool(first_attention)
        elif page.locator("textarea").count():
            page.fill("textarea", "They looked alike; I went with my gut.")
            page.click("#jspsych-survey-text-next")
        elif page.locator("button.jspsych-btn").count():
            page.locator("button.jspsych-btn").first.click()
        page.wait_for_timeout(40)
    wait_js(page, "document.getElementById('upload-status').dataset.state")
    status = page.locator("#upload-status").get_attribute("data-state")
    code = page.inner_text("#completion-code")
    with page.expect_download() as dl:
        page.click("#download")
    path = tmp / dl.value.suggested_filename
    dl.value.save_as(path)
    page.close()
    assert not errors, errors
    return {"log": log, "csv": path, "spreads": spreads, "status": status, "code": code}


@pytest.mark.slow
@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed (scripts/setup.sh installs it)")
def test_two_participants_complete_the_study_in_chromium(built_study, tmp_path, capsys):
    from playwright.sync_api import sync_playwright

    from skinrender.study.serve import make_server

    server = make_server(built_study, port=0, quiet=True)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    public = json.loads((built_study / "site" / "trials.json").read_text())
    key = json.loads((built_study / "private" / "answer_key.json").read_text())["stimuli"]
    shot = tmp_path / "survey.png"
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=["--autoplay-policy=no-user-gesture-required"])
            try:
                runs = [_participant(browser, f"{server.url}?list={k}&pid=person{k}", np.random.default_rng(k),
                                     k == 1, tmp_path, shot if k == 0 else None) for k in range(2)]
            finally:
                browser.close()
    finally:
        server.shutdown()
        server.server_close()
    for k, run in enumerate(runs):
        assert run["status"] == "saved" and run["code"] == public["completion_code"]
        assert max(run["spreads"]) < 0.1                       # the three clips play together
        posted = built_study / "results" / f"person{k}.csv"
        assert posted.read_bytes() == run["csv"].read_bytes()  # the download is what the server saved
        rows = parse_results(posted.read_text(), posted.name)
        trials = {t["trial_id"]: t for t in public["lists"][k]["trials"]}
        answered = {(r["trial_id"], r["item"]): r for r in rows if r["block"] != "open"}
        assert len(answered) == sum(len(t["items"]) for t in trials.values()) == len(run["log"])
        for entry in run["log"]:
            r = answered[(entry["trial_id"], entry["item"])]
            assert r["response"] == entry["response"] and r["list_index"] == k
            assert {p: r[p] for p in POSITIONS} == entry["shown"] == trials[entry["trial_id"]]["positions"]
            assert r["chosen"] == entry["shown"][entry["response"]]
        assert [r["response"] for r in rows if r["block"] == "open"] == ["They looked alike; I went with my gut."]
    rc = main(["study", "analyze", str(runs[0]["csv"]), str(runs[1]["csv"]), "--study", str(built_study),
               "-o", str(tmp_path / "report")])
    assert rc == 0, capsys.readouterr().err
    rep = json.loads((tmp_path / "report" / "report.json").read_text())
    assert rep["checks"]["excluded"] == ["person1"] and rep["checks"]["included"] == 1
    mine = Counter((key[e["shown"][e["response"]]]["experiment"], key[e["shown"][e["response"]]]["condition"])
                   for e in runs[0]["log"] if e["item"] != "attention")
    for e in rep["experiments"]:
        assert e["overall"]["counts"] == [mine[(e["experiment"], c)] for c in e["conditions"]]
    assert (tmp_path / "report" / "figure.png").stat().st_size > 1000
    if DOCS:
        Path(DOCS).mkdir(exist_ok=True)
        shutil.copyfile(shot, Path(DOCS) / "study_survey.png")


@pytest.mark.parametrize("sub", ["build", "serve", "analyze", "simulate", "power"])
def test_every_study_command_has_help(sub, capsys):
    with pytest.raises(SystemExit) as e:
        main(["study", sub, "--help"])
    out = capsys.readouterr().out
    assert e.value.code == 0 and "example:" in out and f"skinrender study {sub}" in out


def test_skin_type_variants_of_an_avatar_bundle(tmp_path, astronaut_png):
    """--skin-types: a bundle becomes one face per type, its melanin median over skin the type's fraction
    (skinrender.optics.layers.FITZPATRICK_MELANIN, Jacques 1998); photos stay as they are."""
    from skinrender.avatar.bundle import load_bundle
    from skinrender.optics.layers import FITZPATRICK_MELANIN
    from skinrender.study.build import StudyOptions, build_study, skin_type_faces
    from tests.helpers import make_sphere_bundle

    b = make_sphere_bundle(tmp_path / "sphere")
    private = tmp_path / "private"
    entries = skin_type_faces([astronaut_png, b], ["photo", "bundle"], ("II", "V"), private)
    assert [(e[1], e[2], e[3]) for e in entries] == [("photo", "f01", None), ("bundle", "f02-II", "II"),
                                                     ("bundle", "f02-V", "V")]
    assert entries[0][0] == Path(astronaut_png)
    for path, _, _, t in entries[1:]:
        d = load_bundle(path)
        skin = d.load_map("skin_mask") > 0.5
        assert np.median(d.load_map("melanin")[skin]) == pytest.approx(FITZPATRICK_MELANIN[t], rel=1e-5)
        assert private / "bundles" in path.parents
    with pytest.raises(SkinrenderError, match="unknown type"):
        skin_type_faces([b], ["bundle"], ("VII",), private)
    with pytest.raises(SkinrenderError, match="give at least one avatar bundle"):
        build_study([astronaut_png], tmp_path / "s", StudyOptions(skin_types=("II",)), progress=False)
    assert not (tmp_path / "s").exists()
