"""Tests of skinrender.analysis.weights: the weights report over skin types, lights and sensors."""

import pytest

from skinrender.analysis import weights as W
from skinrender.errors import SkinrenderError


def test_table_and_report(fast_lut, tmp_path):
    rows = W.table(("I", "VI"), ("D65", "A"), ("srgb", "sigma"), lut=fast_lut)
    assert len(rows) == 8 and {r["sensor"] for r in rows} == {"srgb", "Sigma SDMerill (NPL)"}
    md = W.markdown_table(rows)
    assert md.count("\n") == 10 and "| VI (0.4) | A | sigma |" in md
    out = tmp_path / "weights"
    rep = W.write_report(out, lut=fast_lut)
    for name in ("report.md", "table.json", "spectra.png", "weights.png", "amplitude.png"):
        assert (out / name).stat().st_size > 500, name
    text = (out / "report.md").read_text()
    assert "## Main table (srgb)" in text and "holds (<" in text and "P_bv" in text
    assert len(rep["rows"]) == 6 * 4 * 3
    with pytest.raises(SkinrenderError, match="already exists"):
        W.write_report(out, lut=fast_lut)
