"""What rPPG networks trained on real people find in skinrender's animations of the astronaut photo.

Prints, per condition and heart rate, the heart rate (BPM) and signal-quality index (SQI) that each open-rppg
network reports on a 10 s, 30 fps lossless clip (8-bit dithered for the network, as skinrender.analysis.observer does).
These are the figures quoted in the README; tests/test_observer.py asserts the default observer's.

    python benchmarks/observer_figures.py [--models EfficientPhys.rlap,FacePhys.rlap]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from skinrender.analysis.observer import DEFAULT_OBSERVER, observe_video
from skinrender.post.animate import AnimateOptions, animate

CASES = [("original", None, None), ("baseline", 90, None), ("proposed", 60, None), ("proposed", 90, None),
         ("proposed", 120, None), ("proposed", 60, "physical"), ("proposed", 90, "physical"),
         ("proposed", 120, "physical")]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", default=f"{DEFAULT_OBSERVER},FacePhys.rlap")
    a = ap.parse_args()
    import imageio.v3 as iio
    import skimage.data

    with tempfile.TemporaryDirectory() as d:
        photo = Path(d) / "astronaut.png"
        iio.imwrite(photo, skimage.data.astronaut())
        clips = []
        for cond, bpm, color in CASES:
            p = Path(d) / f"{cond}_{bpm}_{color}.mkv"
            animate(photo, p, AnimateOptions(condition=cond, heart_rate_bpm=bpm or 90, color=color, duration_s=10,
                                             fps=30), progress=False)
            clips.append((f"{cond}{' physical' if color else ''}", bpm, p))
        print("| clip | BPM | " + " | ".join(f"{m} BPM / SQI" for m in a.models.split(",")) + " |")
        print("|---|---|" + "---|" * len(a.models.split(",")))
        for name, bpm, p in clips:
            cells = []
            for m in a.models.split(","):
                r = observe_video(p, model=m)
                hr = r["heart_rate_bpm"]
                cells.append(f"{hr:.1f} / {r['sqi']:.2f}" if hr is not None else f"- / {r['sqi']:.2f}")
            print(f"| {name} | {bpm or '-'} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
