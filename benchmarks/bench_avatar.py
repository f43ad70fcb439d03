"""Time a 300-frame 512x512 avatar sequence end to end, split into set-up, rendering and writing.

Chromophore maps and the perfusion map are cached: they are made once (``avatar_maps`` at 1/4 of the
texture, ``bake_perfusion``) in the cache folder and reused on later runs; their one-off cost is printed
separately.  The timed run is ``skinrender.avatar.render.render_avatar`` in fast mode:

* set-up: bundle validation and loading, mesh -> PLY, camera and light parameters, pulse;
* rendering: scene load, the primal and the forward derivative (up to the first frame on disk);
* writing: frame synthesis + 300 multichannel EXR frames + sequence.json, then the preview (tone map +
  FFV1 16-bit video + the AOV file).

    python benchmarks/bench_avatar.py [--bundle B.json] [--frames 300] [--resolution 512x512] [--spp 64]

Default bundle: a copy of the shipped scan (``skinrender/data/james_scan``) in ``$SKINRENDER_CACHE/bench_avatar`` (or
``~/.cache/skinrender/bench_avatar``).  Uses the full skin LUT (built on first use).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path



def _cache() -> Path:
    root = os.environ.get("SKINRENDER_CACHE")
    return (Path(root).expanduser() if root else Path.home() / ".cache" / "skinrender") / "bench_avatar"


def prepare_bundle() -> tuple[Path, dict]:
    """The cached james bundle with maps and perfusion; returns (path, one-off seconds)."""
    from skinrender.avatar.bundle import load_bundle, make_bundle
    from skinrender.avatar.maps import avatar_maps
    from skinrender.avatar.perfusion import bake_perfusion

    from skinrender.datasets.scan import JAMES_ATTRIBUTION, JAMES_LICENCE, copy_james_scan

    d = _cache()
    d.mkdir(parents=True, exist_ok=True)
    b = d / "james.avatar.json"
    cost = {}
    if not b.is_file():
        make_bundle(copy_james_scan(d), licence=JAMES_LICENCE, attribution=JAMES_ATTRIBUTION)
    maps = load_bundle(b).map_paths
    if "melanin" not in maps:
        t = time.perf_counter()
        avatar_maps(b, scale=0.25)
        cost["avatar_maps_s"] = time.perf_counter() - t
    if "perfusion" not in load_bundle(b).map_paths:
        t = time.perf_counter()
        bake_perfusion(b)
        cost["bake_perfusion_s"] = time.perf_counter() - t
    return b, cost


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bundle", default=None)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--resolution", default="512x512")
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--mode", default="fast", choices=["fast", "exact"])
    args = ap.parse_args(argv)

    from skinrender.avatar.render import render_avatar
    from skinrender.render.scene import parse_resolution

    if args.bundle:
        bundle, cost = Path(args.bundle), {}
    else:
        bundle, cost = prepare_bundle()
    for k, v in cost.items():
        print(f"one-off (now cached) {k}: {v:.1f} s")
    res = parse_resolution(args.resolution)
    with tempfile.TemporaryDirectory(prefix="bench_avatar_") as tmp:
        t0 = time.perf_counter()
        r = render_avatar(bundle, Path(tmp) / "seq", frames=args.frames, fps=30.0, bpm=72.0, spp=args.spp,
                          resolution=res, mode=args.mode, progress=False)
        total = time.perf_counter() - t0
    setup, render = r["seconds_setup"], r["seconds_render"]
    writing = r["seconds_writing_frames"] + r["seconds_writing_preview"]
    print(f"{args.frames} frames {res[0]}x{res[1]}, {args.spp} spp, {args.mode} mode, {r['sidecar']['parameters']['variant']}")
    print(f"  set-up     {setup:8.2f} s")
    print(f"  rendering  {render:8.2f} s  (scene load + primal + forward derivative)")
    print(f"  writing    {writing:8.2f} s  (frames + EXR {r['seconds_writing_frames']:.2f} s, "
          f"preview {r['seconds_writing_preview']:.2f} s)")
    print(f"  total      {total:8.2f} s  = {1000 * total / args.frames:.1f} ms/frame")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
