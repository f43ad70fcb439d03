"""The experimental conditions of [McDuff2021] as component choices.

Each condition picks the temporal (waveform), spatial (mask) and colour
component.  *Baseline* is sine + skin segmentation + red; *proposed* is the
data-derived waveform + learned attention mask + 0.23/0.41/0.36; each ablation is
the baseline with one component replaced by the proposed one (the paper's
ablation study, Sec. "Ablation").  *Original* leaves the frames unchanged.

>>> components("ablate-color")
{'waveform': 'sine', 'mask': 'skin', 'color': 'proposed'}
>>> components("proposed", color="red")["color"]
'red'
"""

from __future__ import annotations

from skinrender.errors import SkinrenderError

__all__ = ["CONDITIONS", "PAPER_HEART_RATES_BPM", "components"]

_BASELINE = {"waveform": "sine", "mask": "skin", "color": "red"}
_PROPOSED = {"waveform": "data", "mask": "learned", "color": "proposed"}

CONDITIONS = {
    "original": None,
    "baseline": dict(_BASELINE),
    "proposed": dict(_PROPOSED),
    "ablate-temporal": {**_BASELINE, "waveform": _PROPOSED["waveform"]},
    "ablate-spatial": {**_BASELINE, "mask": _PROPOSED["mask"]},
    "ablate-color": {**_BASELINE, "color": _PROPOSED["color"]},
}

#: Heart-rate variants of the paper's arousal experiment.
PAPER_HEART_RATES_BPM = (60, 90, 120)


def components(condition: str, *, waveform: str | None = None, mask: str | None = None, color: str | None = None) -> dict | None:
    """Component choices of ``condition``; explicit arguments override it. ``None`` for original."""
    if condition not in CONDITIONS:
        raise SkinrenderError(f"unknown condition '{condition}'; choose one of {', '.join(CONDITIONS)}")
    base = CONDITIONS[condition]
    if base is None:
        return None
    out = dict(base)
    for k, v in (("waveform", waveform), ("mask", mask), ("color", color)):
        if v is not None:
            out[k] = v
    return out
