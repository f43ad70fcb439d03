"""The one format of a participant's results: a CSV file, one row per answer.

The survey (``web/study.js``) writes it, :mod:`~skinrender.study.simulate` writes it, ``study serve`` checks it
before saving, ``study analyze`` reads it.  Columns (:data:`COLUMNS`):

==================  ==========================================================================================
``study_id``        the build's id (``trials.json``): results of another study are refused
``participant_id``  from the link (``?PROLIFIC_PID=``, ``?workerId=`` or ``?pid=``) or drawn by the page
``list_index``      the trial list the participant did (``?list=k``)
``trial_index``     the trial's place in the list (0 = first)
``trial_id``        ``<experiment>-<face>``, ``attention-<n>`` or ``open``
``block``           ``forced-choice``, ``ablation``, ``arousal``, ``attention`` or ``open``
``face``            the face's id (``f01``, ...)
``left``, ...       the stimulus id at each position (``middle``, ``right``): the position mapping
``item``            ``natural`` ... ``alive``, ``aroused``, ``attention`` or ``open``
``response``        ``left``/``middle``/``right`` (the open question: its text)
``chosen``          the stimulus id at the chosen position
``expected``        attention checks: the position asked for
``rt_ms``           time from the trial's start to its submission
==================  ==========================================================================================
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

from skinrender.errors import SkinrenderError
from skinrender.study.trials import ATTENTION_BLOCK, OPEN_BLOCK, POSITIONS

__all__ = ["COLUMNS", "MAX_RESULTS_BYTES", "parse_results", "read_results", "results_csv", "check_participant"]

COLUMNS = ("study_id", "participant_id", "list_index", "trial_index", "trial_id", "block", "face", "left",
           "middle", "right", "item", "response", "chosen", "expected", "rt_ms")

#: Largest results file accepted (bytes): a full survey is a few tens of kilobytes.
MAX_RESULTS_BYTES = 10_000_000


def _check_row(row: dict, where: str) -> dict:
    """One answer, typed: ``list_index`` and ``trial_index`` integers, a choice's response a position."""
    try:
        row["list_index"] = int(row["list_index"])
        row["trial_index"] = int(row["trial_index"])
    except (TypeError, ValueError):
        raise SkinrenderError(f"{where}: list_index and trial_index must be whole numbers (got "
                              f"'{row['list_index']}', '{row['trial_index']}'); is this a study results file?") from None
    if row["block"] != OPEN_BLOCK and row["response"] not in POSITIONS:
        raise SkinrenderError(f"{where}: response '{row['response']}' is not one of {', '.join(POSITIONS)}")
    if not row["participant_id"] or not row["study_id"]:
        raise SkinrenderError(f"{where}: participant_id and study_id must not be empty")
    return row


def parse_results(text: str, name: str) -> list[dict]:
    """The rows of a results CSV's text; a one-line error naming ``name`` for anything malformed."""
    if len(text) > MAX_RESULTS_BYTES:
        raise SkinrenderError(f"results '{name}' is larger than {MAX_RESULTS_BYTES} bytes; is it a results file?")
    try:
        reader = csv.DictReader(io.StringIO(text, newline=""))
        header = reader.fieldnames or []
        missing = [c for c in COLUMNS if c not in header]
        if missing:
            raise SkinrenderError(f"results '{name}' lacks the columns {', '.join(missing)}; give the CSV files "
                                  "the survey wrote (or 'skinrender study simulate')")
        rows = []
        for k, row in enumerate(reader, start=2):
            if None in row or any(v is None for v in row.values()):
                raise SkinrenderError(f"results '{name}' line {k}: {len(header)} fields expected")
            rows.append(_check_row({c: row[c] for c in COLUMNS}, f"results '{name}' line {k}"))
    except csv.Error as exc:
        raise SkinrenderError(f"results '{name}' is not a readable CSV file ({exc})") from None
    if not rows:
        raise SkinrenderError(f"results '{name}' holds no answers")
    return rows


def read_results(path) -> list[dict]:
    """:func:`parse_results` of a file, each row carrying its ``source`` (the file's name)."""
    p = Path(path)
    if not p.is_file():
        raise SkinrenderError(f"results file '{p}' does not exist" if not p.exists() else
                              f"results '{p}' is not a file; give the CSV files themselves")
    try:
        text = p.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise SkinrenderError(f"results '{p}' is not a text (UTF-8 CSV) file") from None
    rows = parse_results(text, p.name)
    for r in rows:
        r["source"] = p.name
    return rows


def _check_answer(r: dict, trial: dict | None, public: dict) -> None:
    """A row agrees with its trial in the list: same block, face and stimulus at each position, one of the trial's
    items, a consistent choice."""
    where = f"results '{r.get('source', 'given')}' (participant {r['participant_id']}, trial {r['trial_id']})"
    if r["study_id"] != public["study_id"]:
        raise SkinrenderError(f"{where} belongs to study {r['study_id']}, not this study's {public['study_id']}: "
                              "give the study folder these results were collected with")
    if trial is None:
        raise SkinrenderError(f"{where}: no such trial in list {r['list_index']} of the study's trial list; "
                              "wrong study or trial list")
    if r["block"] != trial["block"] or r["item"] not in trial["items"]:
        raise SkinrenderError(f"{where}: block '{r['block']}' and item '{r['item']}' are not the trial's "
                              f"({trial['block']}: {', '.join(trial['items'])}); wrong study or trial list")
    shown = {p: r[p] for p in trial["positions"]}
    if shown != trial["positions"] or r["face"] != trial["face"]:
        raise SkinrenderError(f"{where}: the stimuli at the positions differ from the study's trial list; wrong "
                              "study or trial list")
    if r["chosen"] != trial["positions"][r["response"]]:
        raise SkinrenderError(f"{where}: 'chosen' is not the stimulus at the '{r['response']}' position")


def check_participant(pid: str, rows: list[dict], public: dict) -> dict:
    """One participant's rows checked against their list in the study's ``trials.json`` (``public``): a one-line
    error for a row that is not an answer to a trial of that list; returns the answers, the trial/item pairs
    ``missing``, the number ``repeated``, the attention checks failed and the open answers."""
    lists = public["lists"]
    li = rows[0]["list_index"]
    if not 0 <= li < len(lists) or any(r["list_index"] != li for r in rows):
        raise SkinrenderError(f"results '{rows[0].get('source', 'given')}' (participant {pid}): list_index {li} is "
                              f"not one list of the study's {len(lists)}; wrong study or trial list")
    trials = {t["trial_id"]: t for t in lists[li]["trials"]}
    seen, answers, repeated, failed, opened = set(), [], 0, 0, []
    for r in rows:
        if r["block"] == OPEN_BLOCK:
            opened.append(r["response"])
            continue
        _check_answer(r, trials.get(r["trial_id"]), public)
        if (r["trial_id"], r["item"]) in seen:
            repeated += 1
            continue
        seen.add((r["trial_id"], r["item"]))
        if r["block"] == ATTENTION_BLOCK:
            failed += r["response"] != trials[r["trial_id"]]["expected"]
        else:
            answers.append(r)
    missing = [f"{t}/{i}" for t, tr in trials.items() for i in tr["items"] if (t, i) not in seen]
    return {"answers": answers, "missing": missing, "repeated": repeated, "attention_failed": failed,
            "open": [o for o in opened if o.strip()], "list_index": li}


def results_csv(rows: list[dict]) -> str:
    """Rows as the CSV text the survey writes (every field quoted, as ``study.js`` does).

    >>> parse_results(results_csv([dict.fromkeys(COLUMNS, "x") | {"list_index": 0, "trial_index": 1,
    ...                            "response": "left"}]), "t")[0]["trial_index"]
    1
    """
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=COLUMNS, quoting=csv.QUOTE_ALL, lineterminator="\r\n", extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({c: "" if r.get(c) is None else r[c] for c in COLUMNS})
    return buf.getvalue()
