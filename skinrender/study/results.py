"""The one format of a participant's results: a CSV file, one row per answer.

The survey (``web/study.js``) writes it, :mod:`~skinrender.study.simulate` writes it, ``study serve`` checks it
before saving, ``study analyze`` reads it.  Columns (:data:`COLUMNS`):

=================  ==========================================================================================
``study_id``       the build's id (``trials.json``): results of another study are refused
``participant_id`` from the link (``?PROLIFIC_PID=``, ``?workerId=`` or ``?pid=``) or drawn by the page
``list_index``     the trial list the participant did (``?list=k``)
``trial_index``    the trial's place in the list (0 = first)
``trial_id``       ``<experiment>-<face>``, ``attention-<n>`` or ``open``
``block``          ``forced-choice``, ``ablation``, ``arousal``, ``attention`` or ``open``
``face``           the face's id (``f01``, ...)
``left``, ...      the stimulus id at each position (``middle``, ``right``): the position mapping
``item``           ``natural`` ... ``alive``, ``aroused``, ``attention`` or ``open``
``response``       ``left``/``middle``/``right`` (the open question: its text)
``chosen``         the stimulus id at the chosen position
``expected``       attention checks: the position asked for
``rt_ms``          time from the trial's start to its submission
=================  ==========================================================================================
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

from skinrender.errors import SkinrenderError
from skinrender.study.trials import OPEN_BLOCK, POSITIONS

__all__ = ["COLUMNS", "parse_results", "read_results", "results_csv"]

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
