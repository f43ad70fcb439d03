"""The paper's stimulus set: every condition at each heart rate, from one input.

[McDuff2021] compares original, baseline and proposed (experiment 1), the three
ablations (experiment 2) and 60/90/120 BPM (the arousal experiment).
:func:`write_stimuli` writes each as a lossless 16-bit FFV1 clip with its sidecar
and mask, plus ``index.json``; the folder appears only when all are done.
"""

from __future__ import annotations

from pathlib import Path

from skinrender.io.atomic import atomic_dir, check_output_path, write_json_atomic
from skinrender.post.animate import AnimateOptions, animate
from skinrender.post.conditions import CONDITIONS, PAPER_HEART_RATES_BPM

__all__ = ["write_stimuli"]


def write_stimuli(input_path, out_dir, *, heart_rates_bpm=PAPER_HEART_RATES_BPM, conditions=tuple(CONDITIONS),
                  duration_s: float = 10.0, fps: float = 30.0, overwrite: bool = False, progress: bool = True,
                  seed: int = 0) -> dict:
    out_dir = Path(out_dir)
    check_output_path(out_dir, overwrite)
    clips = []
    with atomic_dir(out_dir, overwrite=overwrite) as tmp:
        for bpm in heart_rates_bpm:
            for cond in conditions:
                if cond == "original" and bpm != heart_rates_bpm[0]:
                    continue  # one original clip is enough
                name = "original.mkv" if cond == "original" else f"{cond}_{bpm:g}bpm.mkv"
                side = animate(input_path, tmp / name, AnimateOptions(condition=cond, heart_rate_bpm=bpm,
                                                                        duration_s=duration_s, fps=fps, seed=seed),
                               progress=progress)
                clips.append({"file": name, "condition": cond, "heart_rate_bpm": None if cond == "original" else bpm,
                              "components": side["components"], "gamma": side["gamma"]})
        write_json_atomic(tmp / "index.json", {"input": Path(input_path).name, "clips": clips})
    return {"clips": clips}
