"""``skinrender dataset build``: the clip plan made on a Dask distributed cluster.

* **Cluster**: a ``LocalCluster`` on this machine by default (``workers`` processes, one thread each, bound to
  127.0.0.1, no dashboard), or any running Dask scheduler (``scheduler="tcp://HOST:PORT"``: ``dask scheduler`` and
  ``dask worker ADDRESS --nthreads 1`` started by hand, or SLURM/PBS jobs started by ``dask-jobqueue``; README,
  "Synthetic datasets").  Workers need skinrender installed and the output folder and sources at the same paths
  (a shared file system): they write each clip straight into it.
* **Tasks**: one per clip, keyed ``clip-KEY-FORMAT`` (:func:`skinrender.batch.plan.clip_key`: the clip's parameters,
  its source's content and the package version), running :func:`skinrender.batch.clip.make_clip`; the task carries
  the clip's parameters and paths only, never pixels.  A failed task is retried up to the manifest's ``retries``
  (default 2) times, then reported with its error in ``build_report.json``, ``build.log`` and the dataset card's
  ``clips.csv``, and the command fails after the others are done: a clip is never dropped silently.
* **Resuming**: clips whose completion marker is there are skipped before anything is submitted; a rerun redoes
  only missing, broken or failed clips (:mod:`skinrender.batch.clip`).
* **Before any work**: the manifest is checked (:mod:`skinrender.batch.manifest`), and the output: a new folder or
  one this command made from the same manifest, not inside a source's folder, not containing a source; then the
  output is locked for the run (:func:`skinrender.io.outputs.output_lock`).
* **Once per dataset** (on the client): each skin type's derived bundle (:mod:`skinrender.avatar.skin_type`) in
  ``DIR/bundles/``, and the look-up table built into the cache if it is missing.
* **Progress**: a bar on a terminal (tqdm, only when stderr is a TTY) and ``build.log``, one line per finished clip.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import time
from pathlib import Path

from skinrender.errors import Interrupted, SkinrenderError

__all__ = ["DATASET_MARKER", "build_dataset", "check_dataset_output", "prepare_bundles", "default_workers"]

#: The file that marks a folder as a dataset skinrender built (and from which manifest).
DATASET_MARKER = ".skinrender-dataset.json"


def default_workers() -> int:
    """One worker per two cores: a clip keeps about two busy by itself (Mitsuba's and the encoders' threads);
    ``benchmarks/bench_batch.py`` measured two workers on 2 shared cores at 0.65x the clips per hour of one."""
    return max(1, (os.cpu_count() or 1) // 2)


def check_dataset_output(out, manifest) -> Path:
    """The output folder checked before any work (module docstring)."""
    from skinrender.io.outputs import prepare_output

    out = prepare_output(out, existing_ok=True, inputs=[s.path for s in manifest.sources.values()] + [manifest.path],
                         what="dataset folder")
    res = out.resolve()
    for s in manifest.sources.values():
        folder = s.path.parent
        if res == folder or folder in res.parents:
            raise SkinrenderError(f"output '{out}' is inside the folder of source '{s.id}' ({folder.name}/); "
                                  "write the dataset elsewhere")
    if out.exists():
        if not out.is_dir():
            raise SkinrenderError(f"output '{out}' exists and is not a folder")
        try:
            mark = json.loads((out / DATASET_MARKER).read_text())
        except (OSError, ValueError):
            mark = None
        if mark is None and any(out.iterdir()):
            raise SkinrenderError(f"output '{out}' exists and is not a dataset skinrender built; choose a new folder")
        if mark is not None and mark.get("digest") != manifest.digest:
            raise SkinrenderError(f"output '{out}' holds a dataset of another manifest (or changed sources); "
                                  "choose a new folder")
    return out


def prepare_bundles(manifest, clips: list[dict], out: Path) -> None:
    """Set ``clip["bundle_path"]`` of avatar clips; write each skin type's derived bundle once."""
    from skinrender.avatar.bundle import validate_bundle
    from skinrender.avatar.skin_type import derive_skin_type_bundle

    made: dict = {}
    for c in clips:
        if c["kind"] != "avatar":
            continue
        st = c["params"]["skin_type"]
        if st == "as-is":
            c["bundle_path"] = c["source_path"]
            continue
        key = (c["source"], st)
        if key not in made:
            src = manifest.sources[c["source"]]
            folder = out / "bundles" / f"{src.id}-{st}-{src.sha256[:8]}"
            path = folder / src.path.name
            if not (path.is_file() and validate_bundle(path).ok):
                folder.parent.mkdir(exist_ok=True)
                path = derive_skin_type_bundle(src.path, st, folder, overwrite=folder.exists())
            made[key] = str(path)
        c["bundle_path"] = made[key]


def _client(scheduler: str | None, workers: int):
    """``(client, cluster or None, description)``."""
    from dask.distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout="30s")
        except OSError as exc:
            raise SkinrenderError(f"cannot reach the Dask scheduler at '{scheduler}' ({exc}); start it with "
                                  "`dask scheduler` or check the address") from None
        return client, None, f"scheduler {scheduler}"
    import logging

    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=None, silence_logs=logging.CRITICAL)   # errors: our report
    return Client(cluster), cluster, f"LocalCluster, {workers} worker process(es)"


def _log_line(log, clip: dict, r: dict) -> None:
    t = r.get("seconds") or {}
    when = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    what = f"error: {r['error']}" if r["status"] == "failed" else \
        " ".join(f"{k} {t[k]:.2f} s" for k in ("setup", "render", "write") if k in t)
    log.write(f"{when} subject {clip['subject']} {clip['key']} {clip['source']} {r['status']} {what}\n")
    log.flush()


def _run(clips: list[dict], out: Path, fmt: str, scheduler, workers: int, retries: int, progress: bool) -> tuple:
    """Submit the clips, collect every result or error; returns (results by key, cluster description)."""
    from dask.distributed import as_completed
    from tqdm import tqdm

    from skinrender.batch.clip import make_clip

    client, cluster, desc = _client(scheduler, workers)
    results, futures, interrupted = {}, {}, False
    try:
        with open(out / "build.log", "a", encoding="utf-8") as log:
            log.write(f"# build of {len(clips)} clip(s), format {fmt}, on {desc}\n")
            for c in clips:
                f = client.submit(make_clip, c, str(out), fmt, key=f"clip-{c['key']}-{fmt}", retries=retries)
                futures[f.key] = (f, c)
            bar = tqdm(total=len(clips), desc="dataset", unit="clip", disable=None if progress else True)
            for f in as_completed([f for f, _ in futures.values()]):
                c = futures[f.key][1]
                if f.status == "error":
                    r = {"status": "failed", "error": " ".join(str(f.exception()).split())[:2000]}
                else:
                    r = f.result()
                results[c["key"]] = r
                _log_line(log, c, r)
                bar.update()
            bar.close()
    except KeyboardInterrupt:
        interrupted = True
        client.cancel([f for f, _ in futures.values()])
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    if interrupted:
        _clean_partials(out, clips, fmt)
        raise Interrupted("finished clips are kept; rerun the same command to make the rest")
    return results, desc


def _clean_partials(out: Path, clips: list[dict], fmt: str) -> None:
    """Remove the temporary folders and files of writers that are gone (the local workers, after Ctrl-C)."""
    from skinrender.batch.clip import clip_dir
    from skinrender.batch.exports import export_paths
    from skinrender.io.outputs import clean_stale_partials

    for c in clips:
        for target in [clip_dir(out, c)] + export_paths(out, fmt, c["subject"]):
            clean_stale_partials(target)


def _skipped(out: Path, clip: dict) -> dict:
    from skinrender.batch.clip import clip_dir, read_marker

    m = read_marker(clip_dir(out, clip)) or {}
    return {"status": "skipped", "exports": m.get("exports", []), "seconds": m.get("seconds", {})}


def _report(out: Path, clips: list[dict], results: dict, fmt: str, desc: str, seconds: float) -> dict:
    from skinrender.io.atomic import write_json_atomic

    count = {s: sum(r.get("status") == s for r in results.values()) for s in ("made", "exported", "skipped", "failed")}
    failed = [{"subject": c["subject"], "key": c["key"], "source": c["source"], "error": results[c["key"]]["error"]}
              for c in clips if results.get(c["key"], {}).get("status") == "failed"]
    report = {"format": fmt, "cluster": desc, "clips": len(clips), **count, "failed_clips": failed,
              "seconds_wall": round(seconds, 3),
              "seconds": {k: round(sum((r.get("seconds") or {}).get(k, 0.0) for r in results.values()
                                       if r.get("status") == "made"), 3) for k in ("setup", "render", "write")}}
    write_json_atomic(out / "build_report.json", report)
    return report


def build_dataset(manifest_path, out, *, fmt: str = "native", scheduler: str | None = None,
                  workers: int | None = None, progress: bool = True) -> dict:
    """Build the manifest's dataset into ``out`` (module docstring); returns the build report
    (``made``/``exported``/``skipped``/``failed`` counts, ``failed_clips`` with their errors, timings)."""
    from skinrender.batch.clip import clip_done
    from skinrender.batch.exports import FORMATS, write_dataset_card
    from skinrender.batch.manifest import load_manifest
    from skinrender.batch.plan import plan_clips
    from skinrender.io.atomic import write_json_atomic
    from skinrender.io.outputs import output_lock

    if fmt not in FORMATS:
        raise SkinrenderError(f"unknown --format '{fmt}'; choose one of {', '.join(FORMATS)}")
    workers = default_workers() if workers is None else int(workers)
    if workers < 1:
        raise SkinrenderError(f"--workers must be at least 1, got {workers}")
    t0 = time.perf_counter()
    manifest = load_manifest(manifest_path)
    out = check_dataset_output(out, manifest)
    clips = plan_clips(manifest)
    with output_lock(out):
        out.mkdir(exist_ok=True)
        (out / "clips").mkdir(exist_ok=True)
        write_json_atomic(out / DATASET_MARKER, {"writer": "skinrender", "digest": manifest.digest,
                                                 "manifest": manifest.path.name})
        prepare_bundles(manifest, clips, out)
        if any(c["kind"] == "avatar" for c in clips) and not scheduler:
            from skinrender.optics.lut import default_lut_path, load_lut

            load_lut(default_lut_path(fast=manifest.render.get("lut") == "fast"))   # built once, not per worker
        results = {c["key"]: _skipped(out, c) for c in clips if clip_done(out, c, fmt)}
        todo = [c for c in clips if c["key"] not in results]
        desc = "nothing to do"
        if todo:
            made, desc = _run(todo, out, fmt, scheduler, min(workers, len(todo)), manifest.retries, progress)
            results.update(made)
        write_dataset_card(out, manifest, clips, results, fmt)
        return _report(out, clips, results, fmt, desc, time.perf_counter() - t0)
